import fcntl
import os
import signal
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from helpers import wait_for  # noqa: E402, F401  (tests import it from here too)

from rollobs_app import scenario as sc  # noqa: E402

# A shell without job control starts background commands with SIGINT ignored, and the
# processes the tests start would inherit that: their Ctrl-C tests would see no Ctrl-C.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# The tiers (docs/contributing.md): every test carries exactly one of these markers
# (pyproject.toml registers them), a module by ``pytestmark``, a test by its decorator;
# ``slow`` comes on top of one of them.
TIERS = ("unit", "integration", "browser")


@pytest.hookimpl(tryfirst=True)  # before ``-m`` deselects: every collected test is checked
def pytest_collection_modifyitems(config, items):
    wrong = []
    for item in items:
        tiers = {m.name for m in item.iter_markers() if m.name in TIERS}
        if len(tiers) != 1:
            wrong.append(f"{item.nodeid}: {', '.join(sorted(tiers)) or 'no tier'}")
    if wrong:
        raise pytest.UsageError(
            "each test needs exactly one of the markers "
            + ", ".join(TIERS)
            + " (tests/conftest.py):\n  "
            + "\n  ".join(wrong)
        )
    # ``-m unit`` replaces the default ``-m "not slow"``: slow tests still need asking for
    if "slow" not in (config.getoption("markexpr") or ""):
        slow = [item for item in items if item.get_closest_marker("slow") is not None]
        if slow:
            config.hook.pytest_deselected(items=slow)
            items[:] = [item for item in items if item.get_closest_marker("slow") is None]


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item, nextitem):
    """A selected test whose function has ``start_early`` (a class: its constructor
    starts a long background process, e.g. a numba compile) starts it when the first
    test of its file starts, so that it runs beside the file's other tests; the test
    finds it as ``request.node.started`` and cleans it up (``cleanup()``), or the
    session's end does. Per file, not per session: under pytest-xdist every worker
    collects every test, and only the worker running the file (``--dist loadfile``)
    may start its work."""
    if getattr(item.session, "_started_early", None) == item.path:
        return
    item.session._started_early = item.path
    for other in item.session.items:
        start = getattr(getattr(other, "function", None), "start_early", None)
        if start is not None and other.path == item.path and not hasattr(other, "started"):
            try:
                other.started = start()
            except Exception:  # the test starts it again itself, and reports what fails
                other.started = None


def pytest_sessionfinish(session):
    for item in getattr(session, "items", ()):
        started = getattr(item, "started", None)
        if started is not None:
            started.cleanup()


@pytest.fixture(scope="session")
def compiled_engine(tmp_path_factory):
    """The compiled engine's kernels in numba's cache, loaded in this process (a clean
    clone compiles them once here, ~3 min), so that the test's timing or stderr sees no
    compilation. The integration and browser tiers have it (``_engine_for_the_tier``);
    a unit test that needs it asks for it by name. Under pytest-xdist one worker
    compiles while the others wait for it (a lock beside the workers' temporary
    folders), then load the cache."""
    run = tmp_path_factory.getbasetemp()  # a worker's: the run's folder has one per worker
    lock = (run.parent if os.environ.get("PYTEST_XDIST_WORKER") else run) / "rollobs-compiled-engine.lock"
    with open(lock, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        sc.warm_engine(batch=True)


@pytest.fixture(autouse=True)
def _engine_for_the_tier(request):
    """Commands, servers and pages run the compiled engine: the tests of those tiers get
    it warm; the unit tier compiles only what a test itself runs. Under pytest-xdist, in
    a run with other tiers than the unit tier, a worker loads it before its first test:
    its unit tests then see the engine as they do after the first integration tests of
    a serial run, whichever files the worker is given first."""
    if request.node.get_closest_marker("unit") is None or _beside_other_tiers(request.session):
        request.getfixturevalue("compiled_engine")


def _beside_other_tiers(session) -> bool:
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return False
    if not hasattr(session, "_rollobs_beside"):
        session._rollobs_beside = any(item.get_closest_marker("unit") is None for item in session.items)
    return session._rollobs_beside


@pytest.fixture(scope="session")
def paper():
    return sc.load(ROOT / "scenarios" / "paper_mu_split.toml")


@pytest.fixture(scope="session")
def paper_traj(paper):
    """The paper's 10 s run with the default scheme (about 5 s of CPU)."""
    from rollobs_app.scenario import simulate_scenario

    return simulate_scenario(paper)
