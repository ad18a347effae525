"""Screenshots of the real Rerun viewer, headless: a private Xvfb display and ``rerun --screenshot-to``.

Needs Debian's ``xvfb`` and ``mesa-vulkan-drivers`` (software Vulkan); no GPU.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import importlib.util
import os
import select
import shutil
import signal
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from swarmcore.errors import ConfigError, SwarmError

SCREEN = (1920, 1080)  # [px] the virtual screen, larger than the window so the pointer can be parked off it
WINDOW = "1280x720"  # [points] the viewer window
DISPLAY_TIMEOUT_S = 10.0  # [s] for Xvfb to report its display number
SHOT_TIMEOUT_S = 120.0  # [s] for one screenshot
STOP_TIMEOUT_S = 5.0  # [s] for Xvfb to exit after SIGTERM
INSTALL_HINT = "apt-get install xvfb mesa-vulkan-drivers"


class ScreenshotError(SwarmError, RuntimeError):
    """Xvfb or the viewer failed; the message is one line."""


def require_xvfb() -> str:
    """The Xvfb executable; ConfigError with the install command if there is none."""
    exe = shutil.which("Xvfb")
    if exe is None:
        raise ConfigError(f"--screenshot needs Xvfb, which is not installed: {INSTALL_HINT}")
    return exe


@contextmanager
def virtual_display(*, screen: tuple[int, int] = SCREEN, timeout_s: float = DISPLAY_TIMEOUT_S) -> Iterator[str]:
    """Run a private Xvfb on a free display number; yields ``":N"`` and stops Xvfb on exit.

    Raises
    ------
    ConfigError : Xvfb is not installed.
    ScreenshotError : Xvfb did not start.
    """
    exe = require_xvfb()
    read_fd, write_fd = os.pipe()
    try:
        with tempfile.TemporaryFile() as errors:
            try:
                proc = subprocess.Popen(
                    [exe, "-displayfd", str(write_fd), "-screen", "0", f"{screen[0]}x{screen[1]}x24",
                     "-nolisten", "tcp"],
                    pass_fds=(write_fd,), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=errors,
                    start_new_session=True)
            finally:
                os.close(write_fd)
            try:
                number = _read_display(read_fd, timeout_s=timeout_s)
                if number is None:
                    errors.seek(0)
                    tail = errors.read().decode("utf-8", "replace").strip().splitlines()[-1:]
                    raise ScreenshotError(f"Xvfb did not start within {timeout_s:g} s"
                                          + (f": {tail[0]}" if tail else ""))
                yield f":{number}"
            finally:
                _stop(proc)
    finally:
        os.close(read_fd)


def _read_display(fd: int, *, timeout_s: float) -> str | None:
    """The display number Xvfb writes to ``-displayfd`` once it accepts connections; None on EOF or timeout."""
    data = b""
    while not data.endswith(b"\n"):
        ready, _, _ = select.select([fd], [], [], timeout_s)
        chunk = os.read(fd, 64) if ready else b""
        if not chunk:
            return None
        data += chunk
    return data.decode().strip() or None


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def park_pointer(display: str, *, x: int, y: int) -> bool:
    """Move the X pointer to (x, y) so no tooltip shows in the shot; False if libX11 is not available."""
    name = ctypes.util.find_library("X11")
    if name is None:
        return False
    x11 = ctypes.CDLL(name)
    x11.XOpenDisplay.argtypes, x11.XOpenDisplay.restype = [ctypes.c_char_p], ctypes.c_void_p
    x11.XDefaultRootWindow.argtypes, x11.XDefaultRootWindow.restype = [ctypes.c_void_p], ctypes.c_ulong
    x11.XWarpPointer.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_ulong, *[ctypes.c_int] * 2,
                                 *[ctypes.c_uint] * 2, *[ctypes.c_int] * 2]
    x11.XSync.argtypes = [ctypes.c_void_p, ctypes.c_int]
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    handle = x11.XOpenDisplay(display.encode())
    if not handle:
        return False
    try:
        x11.XWarpPointer(handle, 0, x11.XDefaultRootWindow(handle), 0, 0, 0, 0, x, y)
        x11.XSync(handle, 0)
    finally:
        x11.XCloseDisplay(handle)
    return True


def viewer_binary() -> Path:
    """The ``rerun`` executable that rerun-sdk ships (its ``rerun`` script is a wrapper around it)."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is None or spec.origin is None:
        raise ConfigError("--screenshot needs the Rerun viewer (rerun-sdk's rerun_cli), which is not installed")
    return Path(spec.origin).with_name("rerun")


def screenshot_blueprint(path: Path, *, application_id: str) -> Path:
    """The recording's default blueprint, with the time cursor following the end of the data."""
    import rerun.blueprint as rrb

    from recorder.layout import default_blueprint

    base = default_blueprint()
    rrb.Blueprint(base.root_container, rrb.TimePanel(state="collapsed", play_state="following"),
                  collapse_panels=base.collapse_panels).save(application_id, path)
    return path


def optimize_recording(recording: Path, *, out: Path, timeout_s: float = SHOT_TIMEOUT_S) -> Path:
    """``rerun rrd optimize``: a recorder's many small chunks merged into few large ones.

    The viewer loads a file chunk by chunk and takes its screenshot after a fixed number of
    frames; with thousands of chunks (the paper run) some entities are not loaded by then.
    """
    try:
        r = subprocess.run([str(viewer_binary()), "rrd", "optimize", str(recording), "-o", str(out)],
                           stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise ScreenshotError(f"rerun rrd optimize took more than {timeout_s:g} s for {recording}") from None
    if r.returncode != 0 or not out.is_file():
        tail = r.stderr.strip().splitlines()[-1:]
        raise ScreenshotError(f"rerun rrd optimize failed on {recording}" + (f": {tail[0]}" if tail else ""))
    return out


def take_screenshot(recording: Path, *, out: Path, display: str, application_id: str = "swarm-sync",
                    window: str = WINDOW, timeout_s: float = SHOT_TIMEOUT_S) -> Path:
    """Render ``recording`` in the Rerun viewer on ``display`` and save the window as PNG ``out``.

    Parameters
    ----------
    recording : the .rrd file.
    out : the PNG to write (replaced if it exists).
    display : an X display such as ``":3"``, e.g. from :func:`virtual_display`.
    application_id : the recording's application id, which the screenshot blueprint must share.
    window : the window size in points, "WIDTHxHEIGHT"; the image is twice that in pixels.
    timeout_s : longest wait for the viewer [s].

    Raises
    ------
    ScreenshotError : the viewer failed, timed out or wrote no image.
    """
    park_pointer(display, x=SCREEN[0] - 1, y=SCREEN[1] - 1)
    out.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="swarm-shot-") as tmp:
        runtime = Path(tmp) / "xdg"
        runtime.mkdir(mode=0o700)
        blueprint = screenshot_blueprint(Path(tmp) / "shot.rbl", application_id=application_id)
        compact = optimize_recording(recording, out=Path(tmp) / "recording.rrd", timeout_s=timeout_s)
        env = {k: v for k, v in os.environ.items() if k != "WAYLAND_DISPLAY"}
        env.update(DISPLAY=display, XDG_RUNTIME_DIR=str(runtime), RUST_LOG="error")  # no warning toasts in the shot
        cmd = [str(viewer_binary()), str(compact), str(blueprint), "--screenshot-to", str(out),
               "--window-size", window, "--port", "auto", "--bind", "127.0.0.1", "--hide-welcome-screen"]
        with open(Path(tmp) / "viewer.log", "w+b") as log:
            proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                                    start_new_session=True)
            try:
                code = proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                raise ScreenshotError(f"the Rerun viewer took more than {timeout_s:g} s for {recording}") from None
            log.seek(0)
            tail = log.read().decode("utf-8", "replace").strip().splitlines()[-1:]
    if code != 0 or not out.is_file() or out.stat().st_size == 0:
        raise ScreenshotError(f"the Rerun viewer wrote no screenshot of {recording} (status {code})"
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
