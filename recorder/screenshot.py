"""Screenshots of the real Rerun viewer, headless: ``xvfb-run rerun RECORDING --screenshot-to PNG``.

Rerun's viewer takes the screenshot itself (``--screenshot-to``, as Rerun does for its own examples);
Debian's ``xvfb-run`` gives it a private virtual display and stops it afterwards. Needs the packages
``xvfb`` and ``mesa-vulkan-drivers`` (software Vulkan); no GPU.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

from recorder.binary import viewer_binary
from swarmcore.errors import ConfigError, SwarmError

WINDOW = "1280x720"  # [points] the viewer window; the image is twice that in pixels
#: [px] the virtual screen: its centre, where X puts the pointer, lies outside the (2x) window at the
#: top left, so no hover tooltip shows in the shot
SCREEN = "5200x3000x24"
SHOT_TIMEOUT_S = 120.0  # [s] for one screenshot
INSTALL_HINT = "apt-get install xvfb mesa-vulkan-drivers"

__all__ = ["ScreenshotError", "require_xvfb", "screenshot_blueprint", "shrink_png", "take_screenshot",
           "viewer_binary"]


class ScreenshotError(SwarmError, RuntimeError):
    """The viewer failed under Xvfb; the message is one line."""


def require_xvfb() -> str:
    """The ``xvfb-run`` executable; ConfigError with the install command if there is none."""
    exe = shutil.which("xvfb-run")
    if exe is None or shutil.which("Xvfb") is None:
        raise ConfigError(f"--screenshot needs Xvfb (xvfb-run), which is not installed: {INSTALL_HINT}")
    return exe


def screenshot_blueprint(path: Path, *, application_id: str, bounds=None) -> Path:
    """The recording's default blueprint, with the time cursor following the end of the data."""
    from recorder.layout import default_blueprint

    default_blueprint(bounds=bounds, play_state="following").save(application_id, path)
    return path


def take_screenshot(recordings: list[Path] | Path, *, out: Path, application_id: str = "swarm-sync",
                    bounds=None, window: str = WINDOW, timeout_s: float = SHOT_TIMEOUT_S) -> Path:
    """Render ``recordings`` in the Rerun viewer on a private virtual display and save the window as ``out``.

    Parameters
    ----------
    recordings : one .rrd file, or several opened together (the viewer shows the last one).
    out : the PNG to write (replaced if it exists).
    application_id : the recordings' application id, which the screenshot blueprint must share.
    bounds : the world view's (x range, y range) [m] (``recorder.layout.world_bounds``).
    window : the window size in points, "WIDTHxHEIGHT"; the image is twice that in pixels.
    timeout_s : longest wait for the viewer [s].

    Raises
    ------
    ConfigError : Xvfb is not installed.
    ScreenshotError : the viewer failed, timed out or wrote no image.
    """
    xvfb_run = require_xvfb()
    recordings = [recordings] if isinstance(recordings, Path) else list(recordings)
    out.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="swarm-shot-") as tmp:
        runtime = Path(tmp) / "xdg"
        runtime.mkdir(mode=0o700)
        blueprint = screenshot_blueprint(Path(tmp) / "shot.rbl", application_id=application_id, bounds=bounds)
        env = {k: v for k, v in os.environ.items() if k not in ("WAYLAND_DISPLAY", "DISPLAY")}
        env.update(XDG_RUNTIME_DIR=str(runtime), RUST_LOG="error")  # no warning toasts in the shot
        cmd = [xvfb_run, "--auto-servernum", "--server-args", f"-screen 0 {SCREEN} -nolisten tcp",
               str(viewer_binary()), *map(str, recordings), str(blueprint), "--screenshot-to", str(out),
               "--window-size", window, "--port", "auto", "--bind", "127.0.0.1", "--hide-welcome-screen"]
        with open(Path(tmp) / "viewer.log", "w+b") as log:
            proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                                    start_new_session=True)
            try:
                code = proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGTERM)  # xvfb-run stops its Xvfb on SIGTERM
                try:
                    proc.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
                raise ScreenshotError(f"the Rerun viewer took more than {timeout_s:g} s for {recordings[-1]}") \
                    from None
            log.seek(0)
            tail = log.read().decode("utf-8", "replace").strip().splitlines()[-1:]
    if code != 0 or not out.is_file() or out.stat().st_size == 0:
        raise ScreenshotError(f"the Rerun viewer wrote no screenshot of {recordings[-1]} (status {code})"
                              + (f": {tail[0]}" if tail else ""))
    return out


def shrink_png(path: Path, *, width: int) -> Path:
    """Rewrite a PNG as RGB, at most ``width`` pixels wide (the viewer renders at 2x), optimized."""
    from PIL import Image  # a dependency of matplotlib

    with Image.open(path) as image:
        image = image.convert("RGB")
    if image.width > width:
        image = image.resize((width, round(image.height * width / image.width)), Image.Resampling.LANCZOS)
    image.save(path, optimize=True)
    return path
