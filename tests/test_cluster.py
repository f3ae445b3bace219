"""`rollobs sweep --dask`: the same rows on a Dask cluster, a lost worker, statistics
over seeds (`--aggregate`), and the one-line errors. A LocalCluster of 2 worker
processes on loopback; under a minute in all."""

import importlib.metadata
import importlib.util
import os
import signal
import sys

import numpy as np
import pytest
from helpers import ROOT, rollobs, scenario_file, wait_for

if importlib.util.find_spec("distributed") is None:  # found without importing it: collection stays quick
    pytest.skip("the dask extra is not installed (pip install 'rollobs[dask]')", allow_module_level=True)

from rollobs_app import sweep as sw  # noqa: E402
from rollobs_app.errors import UserError  # noqa: E402
from rollobs_app.scenario import loads  # noqa: E402
from rollobs_app.sweep import cluster  # noqa: E402
from rollobs_app.sweep.cluster import DaskExecutor, check_workers  # noqa: E402

pytestmark = pytest.mark.integration

SHORT = "[run]\nduration = 0.5\n"
VARY = ["observer.Gamma=1000:8000:log:4", "observer.rho=10:30:lin:2"]  # 8 variations


def test_a_dask_sweep_writes_the_bytes_of_the_local_one(tmp_path):
    scen = scenario_file(tmp_path, SHORT)
    vary = [a for v in VARY for a in ("--vary", v)]
    code, _, err = rollobs(
        "sweep", str(scen), *vary, "--export", str(tmp_path / "local.csv"), "--batch-size", "2", "--quiet"
    )
    assert code == 0, err
    code, _, err = rollobs(
        "sweep",
        str(scen),
        *vary,
        "--export",
        str(tmp_path / "dask.csv"),
        "--batch-size",
        "2",
        "--quiet",
        "--dask",
        "local",
    )
    assert code == 0, err
    local = (tmp_path / "local.csv").read_bytes()
    assert local == (tmp_path / "dask.csv").read_bytes()
    assert len(local.splitlines()) == 1 + 8


def test_a_lost_worker_is_replaced_and_the_rows_are_complete(tmp_path):
    base = loads(SHORT)
    varies = [sw.parse_vary(v) for v in VARY]
    expected = sw.sweep(base, varies, batch_size=1)
    with DaskExecutor("local", n_workers=2) as ex:
        pids = ex.client.run(os.getpid)
        killed = []

        def progress(frac):
            if not killed:  # after the first finished task: one worker dies, mid-sweep
                victim = sorted(pids.values())[0]
                os.kill(victim, signal.SIGKILL)
                killed.append(victim)

        rows = sw.sweep(base, varies, batch_size=1, progress=progress, executor=ex)
    assert killed
    cols = sw.sweep_columns(rows, [v.key for v in varies])
    assert [[repr(r[c]) for c in cols] for r in rows] == [[repr(r[c]) for c in cols] for r in expected]  # nan too


def test_aggregate_over_seeds_against_a_hand_computation(tmp_path):
    scen = scenario_file(tmp_path, SHORT + "[sensors]\nnoise_Y1 = [0.05, 0.05]\nnoise_Y2 = [1.0, 1.0]\n")
    vary = ["--vary", "observer.rho=10:30:lin:2", "--vary", "run.seed=0:3:lin:4"]
    assert rollobs("sweep", str(scen), *vary, "--export", str(tmp_path / "all.csv"), "--quiet")[0] == 0
    code, _, err = rollobs(
        "sweep", str(scen), *vary, "--export", str(tmp_path / "agg.csv"), "--quiet", "--aggregate", "run.seed"
    )
    assert code == 0, err
    all_rows = np.genfromtxt(tmp_path / "all.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    agg = np.genfromtxt(tmp_path / "agg.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert len(agg) == 2 and list(agg.dtype.names[:4]) == ["observerrho", "n_runs", "n_diverged", "n_not_converged"]
    for g in agg:
        runs = all_rows[all_rows["observerrho"] == g["observerrho"]]
        assert g["n_runs"] == 4 and len(runs) == 4
        assert g["n_diverged"] == sum(runs["status"] != "finished")
        for metric in ("rms_state_err", "theta_hat_err_final_1", "theta_hat_relerr_final"):
            x = runs[metric]
            assert g[f"{metric}_mean"] == pytest.approx(x.sum() / 4, rel=1e-9)
            # the CSV's 10 digits, cancelling in x − mean: a tolerance on the scale of x
            assert g[f"{metric}_std"] == pytest.approx(
                np.sqrt(((x - x.mean()) ** 2).sum() / 3), abs=1e-9 * np.abs(x).max()
            )
            s = np.sort(x)  # quantiles by linear interpolation: position q·(n − 1)
            assert g[f"{metric}_q05"] == pytest.approx(s[0] + 0.15 * (s[1] - s[0]), rel=1e-9)
            assert g[f"{metric}_q95"] == pytest.approx(s[2] + 0.85 * (s[3] - s[2]), rel=1e-9)


def test_without_the_extra_dask_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed → ImportError
    code, _, err = rollobs(
        "sweep",
        scenario_file(tmp_path, SHORT),
        "--vary",
        VARY[0],
        "--export",
        tmp_path / "x.csv",
        "--quiet",
        "--dask",
        "local",
    )
    assert code == 2 and err.count("\n") == 1 and "pip install 'rollobs[dask]'" in err


def test_an_unreachable_scheduler_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", 1.0)  # nothing listens there: no need to wait 10 s
    code, _, err = rollobs(
        "sweep",
        scenario_file(tmp_path, SHORT),
        "--vary",
        VARY[0],
        "--export",
        tmp_path / "x.csv",
        "--quiet",
        "--dask",
        "tcp://127.0.0.1:9",
    )
    assert code == 2 and err.count("\n") == 1 and "tcp://127.0.0.1:9" in err


def test_a_worker_without_rollobs_or_with_another_version_is_named():
    mine = "0.1.0"
    check_workers({"tcp://127.0.0.1:1": mine, "tcp://127.0.0.1:2": mine}, mine)
    with pytest.raises(UserError, match=r"worker tcp://10\.0\.0\.7:4242 has no rollobs installed .*0\.1\.0"):
        check_workers({"tcp://10.0.0.7:4242": importlib.metadata.PackageNotFoundError("rollobs")}, mine)
    with pytest.raises(UserError, match=r"worker tcp://h:1 has rollobs 0\.0\.9, this machine rollobs 0\.1\.0"):
        check_workers({"tcp://h:1": "0.0.9"}, mine)


def test_ctrl_c_keeps_the_finished_rows_in_grid_order():
    base = loads(SHORT)
    varies = [sw.parse_vary(v) for v in VARY]
    seen = []

    def progress(frac):
        seen.append(frac)
        if frac >= 0.5:
            raise KeyboardInterrupt

    with pytest.raises(sw.Interrupted) as e:
        sw.sweep(base, varies, batch_size=2, progress=progress)
    expected = sw.sweep(base, varies, batch_size=2)
    assert e.value.missing == 8 - len(e.value.rows) and 0 < len(e.value.rows) < 8
    assert [repr(r) for r in e.value.rows] == [repr(r) for r in expected[: len(e.value.rows)]]  # nan too


def test_aggregate_needs_a_varied_key(tmp_path):
    code, _, err = rollobs(
        "sweep",
        scenario_file(tmp_path, SHORT),
        "--vary",
        VARY[0],
        "--export",
        tmp_path / "x.csv",
        "--aggregate",
        "run.seed",
    )
    assert code == 2 and "--aggregate run.seed" in err and err.count("\n") == 1


@pytest.fixture(autouse=True)
def _root_on_path(monkeypatch):
    monkeypatch.chdir(ROOT)


def test_ctrl_c_in_a_terminal_writes_the_finished_rows_and_says_how_many_are_missing(tmp_path):
    """SIGINT to the whole process group, as Ctrl-C sends it: the workers ignore it, this
    process cancels the tasks, writes the rows so far and closes the cluster."""
    import re
    import subprocess

    from rollobs_app.bench.load import proc_cpu

    # the NumPy engine: slow enough that the sweep is still running once its workers have
    # computed for 10 CPU seconds (16 runs of 4 s take several times that)
    scen = scenario_file(tmp_path, '[run]\nduration = 4.0\n[numerics]\nengine = "numpy"\n')
    out = tmp_path / "int.csv"
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rollobs_app",
            "sweep",
            str(scen),
            "--vary",
            "observer.rho=10:40:lin:16",
            "--export",
            str(out),
            "--dask",
            "local",
            "--batch-size",
            "1",
            "--quiet",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    assert wait_for(
        lambda: proc_cpu(p.pid, children=True) - proc_cpu(p.pid) >= 10.0 or p.poll() is not None, timeout=300.0
    )
    assert p.poll() is None, p.communicate()
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 2 and lines[1] == "rollobs: interrupted", err
    m = re.fullmatch(r"rollobs: warning: interrupted: (\d+) of 16 variations (.*)", lines[0])
    assert m, lines[0]
    done = int(m[1])
    if done:
        assert m[2] == f"written to {out}, {16 - done} missing"
        assert len(out.read_text().splitlines()) == 1 + done
    else:
        assert m[2] == "finished, nothing written" and not out.exists()
