import signal
import time
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rollobs_app import scenario as sc  # noqa: E402

# A shell without job control starts background commands with SIGINT ignored, and the
# processes the tests start would inherit that: their Ctrl-C tests would see no Ctrl-C.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def wait_for(pred, timeout=10.0):
    """Poll ``pred`` until it holds (True) or ``timeout`` s pass (False)."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.01)
    return False


@pytest.fixture(scope="session", autouse=True)
def compiled_engine():
    """The compiled engine's kernels in numba's cache before any test runs (a clean clone
    compiles them once here, ~3 min), so no test's timing or stderr sees a compilation."""
    sc.warm_engine(batch=True)


@pytest.fixture(scope="session")
def paper():
    return sc.load(ROOT / "scenarios" / "paper_mu_split.toml")


@pytest.fixture(scope="session")
def paper_traj(paper):
    """The paper's 10 s run with the default scheme (about 5 s of CPU)."""
    from rollobs_app.scenario import simulate_scenario

    return simulate_scenario(paper)
