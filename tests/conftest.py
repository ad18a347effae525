from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]

# No per-example time limit: on a loaded machine hypothesis' default 200 ms deadline fails correct code
# (test_reference_pack_round_trip did, under a full 2-core load). Speed is measured by benchmarks.
settings.register_profile("swarm-sync", deadline=None)
settings.load_profile("swarm-sync")


@pytest.fixture
def paper_path() -> Path:
    return ROOT / "scenarios" / "paper.toml"


def small_scenario_text(*, robots: int = 5, duration: float = 0.5, mode: str = "sync", extra: str = "") -> str:
    """A small scenario document for runtime tests."""
    return f"""
[swarm]
robots = {robots}
dt = 0.005
duration = {duration}
seed = 3
[formation]
shape = "ellipse"
a0 = 4.0
af = 2.0
b0 = 2.0
bf = 3.0
angle_offset = 9.0
[control]
mode = "{mode}"
[initial]
position_noise = 0.05
{extra}
"""


class OneHostFiles:
    """Host files placing the orchestrator and every process of a run on loopback, on consecutive ports held
    (``reserve_ports``: below the ephemeral range, and no other test's run picks them) until :meth:`close`."""

    def __init__(self) -> None:
        self.held = ExitStack()

    def write(self, path: Path, *, robots: int):
        """The host file for a ``robots``-robot run at ``path``; the run's :class:`Layout` (who listens where)."""
        from orchestrator.deploy.hosts import load_hosts
        from orchestrator.deploy.layout import Layout
        from orchestrator.deploy.ports import reserve_ports

        reserved = self.held.enter_context(reserve_ports(robots + 5, consecutive=True))  # hub, plant, recorder,
        hub, base = reserved.ports[:2]                                                   # 2 viewer ports, agents
        path.write_text(f'[orchestrator]\naddress = "127.0.0.1"\nport = {hub}\n'
                        f'[[host]]\nname = "here"\naddress = "127.0.0.1"\nplant = true\nrobots = "1-{robots}"\n'
                        f"base_port = {base}\n")
        return Layout.from_hosts(load_hosts(path), robots)

    def close(self) -> None:
        self.held.close()


@pytest.fixture
def one_host() -> Iterator[OneHostFiles]:
    """Host files on held loopback ports (:class:`OneHostFiles`), freed when the test ends."""
    files = OneHostFiles()
    yield files
    files.close()


SMALL_MODES = ("sync", "nonsync")
SMALL_ROBOTS = 5


@pytest.fixture(scope="session")
def small_runs(tmp_path_factory) -> dict:
    """One recorded distributed run of ``small_scenario_text(robots=5, duration=0.5, mode=mode)`` per mode
    (``small-<mode>.toml``, run directory ``<mode>``), made once for the session and shared by the tests
    that only read them (tests/test_distributed.py, tests/test_inspect_report.py)."""
    from orchestrator import run

    base = tmp_path_factory.mktemp("small-runs")
    results = {}
    for mode in SMALL_MODES:
        path = base / f"small-{mode}.toml"
        path.write_text(small_scenario_text(robots=SMALL_ROBOTS, duration=0.5, mode=mode))
        results[mode] = run(path, out=base / mode, progress=False)
    return results


def _refuse_constant(name: str):
    raise ValueError(f"not strict JSON: {name}")


def load_strict_json(path: Path):
    """``path`` parsed as strict JSON: NaN, Infinity and -Infinity are errors."""
    import json
    return json.loads(path.read_text(encoding="utf-8"), parse_constant=_refuse_constant)


@pytest.fixture(autouse=True)
def _summaries_are_strict_json(request):
    """Every summary.json a test writes under its tmp_path must be strict JSON (no NaN or Infinity)."""
    yield
    tmp = request.node.funcargs.get("tmp_path") if hasattr(request.node, "funcargs") else None
    if tmp is None:
        return
    for path in Path(tmp).rglob("summary.json"):
        load_strict_json(path)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """A test marked ``loads_machine`` (it loads every core on purpose) runs while no other integration
    test does: it takes a file lock shared by the session's xdist workers exclusively, every other
    integration test takes it shared. Otherwise its load lands on whatever the other worker runs, and
    that test then measures the load, not its subject (docs/testing.md).

    Held for the test's whole protocol, setup and teardown included: a module or session fixture that
    runs a swarm (the shared runs of tests/test_viewer.py, ``small_runs``) is made in the setup of its
    first test, before any function fixture could take the lock. In one process (no xdist) there is no
    other worker to exclude."""
    if item.get_closest_marker("integration") is None or "PYTEST_XDIST_WORKER" not in os.environ:
        yield
        return
    import fcntl

    # a worker's basetemp is <session>/popen-gw<i> (set by xdist): the lock is the session's
    path = Path(item.config.option.basetemp).parent / "machine.lock"
    mode = fcntl.LOCK_EX if item.get_closest_marker("loads_machine") else fcntl.LOCK_SH
    with open(path, "a+") as lock:
        fcntl.flock(lock, mode)
        yield


def pytest_configure(config) -> None:
    """SIGINT back to Python's default if the suite was started with it ignored.

    A shell without job control starts a background job (``bin/test &`` in a script, CI runners) with
    SIGINT ignored, and every process started from it inherits that: a test's Ctrl-C (SIGINT) to a
    ``swarm sweep`` or a ``rerun --save`` it started then did nothing (the sweep ran to its end, exit 0;
    the viewer never exited). The tests send SIGINT as a terminal would; here it acts as in a terminal.
    Runs in the main process and in each xdist worker."""
    import signal

    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


#: The test files that take longest, slowest first (the default suite's wall time of each, on one of the two
#: workers of a 2-core machine: sweep 62 s, endings 36, faults 33, ring 30, pacing 30, distributed 28,
#: inspect_report 27, laws_distributed 15, recorder_loss 15, undeclared 14, viewer 12, hostile_secure 12,
#: security 10; the rest under 8 s each). `bin/test`'s two workers take whole files in collection order,
#: so these go first and the short files fill the end: no long file is left running alone while the
#: other worker idles (docs/testing.md, "Suite time"). Only the order changes, never what runs.
#:
#: One exception comes first of all: the file holding the ``loads_machine`` test (it runs first in its
#: file; a ``heavy`` test, so this matters to ``-m heavy``), followed by the slowest files of tests that
#: start no processes (BESIDE_THE_LOAD). While that test holds the machine to itself, the other worker's
#: integration tests would wait for it (about a minute, loaded); these files have none, so that worker
#: runs them meanwhile instead of waiting.
LOADS_THE_MACHINE = ("test_recorder_loss.py",)
BESIDE_THE_LOAD = ("test_ring.py", "test_overrides.py", "test_inprocess.py", "test_laws.py", "test_independent.py",
                   "test_reference.py", "test_cli.py")
SLOWEST_FIRST = (*LOADS_THE_MACHINE, *BESIDE_THE_LOAD,
                 "test_sweep.py", "test_endings.py", "test_faults.py", "test_pacing.py", "test_distributed.py",
                 "test_inspect_report.py", "test_laws_distributed.py", "test_undeclared.py", "test_viewer.py",
                 "test_hostile_secure.py", "test_security.py", "test_stuck_links.py", "test_misuse.py",
                 "test_chaos.py", "test_multihost.py", "test_docs_examples.py", "test_hostile_network.py")


def pytest_collection_modifyitems(items: list) -> None:
    """The files of SLOWEST_FIRST first, in that order; every other file after them. Within a file, its
    ``loads_machine`` tests first, then the rest in the order collected (a stable sort)."""
    rank = {name: k for k, name in enumerate(SLOWEST_FIRST)}
    items.sort(key=lambda item: (rank.get(item.path.name, len(rank)), item.get_closest_marker("loads_machine") is None))
