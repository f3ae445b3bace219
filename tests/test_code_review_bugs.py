"""The six bugs a code review found (issue "One layer per folder"); each test failed
before its fix."""

import subprocess
import sys
import tracemalloc

import numpy as np
import pytest

from conftest import ROOT

from rollobs_app import scenario as sc
from rollobs_app.core.problem import Event
from rollobs_app.core.simulation import Simulation
from rollobs_app.io import export
from rollobs_app.scenario import ScenarioError, simulate_batch, simulate_scenario


def rollobs(*args):
    return subprocess.run([sys.executable, "-m", "rollobs_app", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)


def one_line_naming(out, name: str) -> str:
    err = out.stderr.strip()
    assert out.returncode == 2 and "Traceback" not in err and "\n" not in err, err
    assert err.startswith("rollobs: error: ") and name in err, err
    return err


# 1. A scenario file that is not UTF-8 -------------------------------------------------------
NOT_UTF8 = {
    "random bytes": bytes(np.random.default_rng(3).integers(128, 256, 400, dtype=np.uint8)),
    "UTF-16 with BOM": "[run]\nduration = 0.1\n".encode("utf-16"),
    "Latin-1": "[meta]\nname = \"caf\xe9\"\n".encode("latin-1"),
    "cut inside a UTF-8 character": "[meta]\nname = \"θ\"\n".encode()[:-4],
}


@pytest.mark.parametrize("kind", NOT_UTF8)
def test_a_scenario_that_is_not_utf8_is_one_line(tmp_path, kind):
    path = tmp_path / "bad.toml"
    path.write_bytes(NOT_UTF8[kind])
    with pytest.raises(ScenarioError) as e:
        sc.load(path)
    assert "\n" not in str(e.value) and str(e.value).startswith(str(path))
    for cmd in (["run", str(path), "--quiet"], ["sweep", str(path), "--vary", "observer.rho=1:2:lin:2",
                                                 "--export", str(tmp_path / "s.csv"), "--quiet"]):
        one_line_naming(rollobs(*cmd), str(path))


def test_a_scenario_with_a_utf8_bom_loads(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes("[run]\nduration = 0.1\n".encode("utf-8-sig"))
    assert sc.load(path).run.duration == 0.1


def test_a_recording_that_is_not_one_is_one_line(tmp_path):
    """--from, replay and figures read .rrd files: text or garbage given as one is one line."""
    for data in (NOT_UTF8["random bytes"], NOT_UTF8["UTF-16 with BOM"], b""):
        path = tmp_path / "bad.rrd"
        path.write_bytes(data)
        for cmd in (["run", "--from", str(path), "--quiet"], ["replay", str(path), "--summary"],
                    ["figures", str(path), "--out", str(tmp_path / "fig")]):
            out = rollobs(*cmd)
            if cmd[0] == "figures" and "matplotlib" in out.stderr:
                continue
            one_line_naming(out, str(path))


# 2. Edits a run cannot carry out mid-run ----------------------------------------------------
@pytest.mark.parametrize("key,value", [("numerics.dt", 1e-3), ("run.pe_window", 0.5), ("run.profile_points", 21),
                                       ("numerics.scheme", "upwind")])
def test_an_event_that_cannot_change_mid_run_is_refused(key, value):
    base = sc.loads("[run]\nduration = 0.2\n")
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")) as e:
        simulate_scenario(base, events=[Event(t=0.1, step=100, key=key, value=value)])
    assert "\n" not in str(e.value) and "mid-run" in str(e.value)


def test_a_recording_with_such_an_event_is_refused_when_loaded(tmp_path):
    from rollobs_app.io.rrd import RrdWriter

    base = sc.loads("[run]\nduration = 0.2\n")
    path = tmp_path / "dt.rrd"
    with RrdWriter(path, base) as w:
        w.event(Event(t=0.1, step=100, key="numerics.dt", value=1e-3))
        simulate_scenario(base, sinks=[w])  # the frames, as recorded before the change was made
        w.close()
    one_line_naming(rollobs("run", "--from", str(path), "--quiet"), str(path))
    # the recording's series still replay
    assert rollobs("replay", str(path), "--summary").returncode == 0


def test_an_event_the_run_can_carry_out_still_applies():
    base = sc.loads("[run]\nduration = 0.2\n")
    tr = simulate_scenario(base, events=[Event(t=0.1, step=100, key="observer.rho", value=5.0)])
    assert tr.status == "finished" and tr.t[-1] == pytest.approx(0.2)


# 3. problem_batch takes the first member's shared values ------------------------------------
@pytest.mark.parametrize("key,value", [("sensors.sample_rate", 50.0), ("lyapunov.gamma", 2.0),
                                       ("lyapunov.alpha", 0.5)])
def test_problem_batch_refuses_members_that_differ_in_a_shared_key(key, value):
    a = sc.loads("[run]\nduration = 0.05\n")
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        sc.problem_batch([a, a.edit(key, value)])


def test_problem_batch_gives_each_member_its_own_seed():
    noisy = sc.loads("[run]\nduration = 0.05\n[sensors]\nnoise_Y1 = [0.05, 0.05]\nnoise_Y2 = [1.0, 1.0]\n")
    members = [noisy.edit("run.seed", s) for s in (4, 9)]
    sim = Simulation(sc.problem_batch(members))
    assert sim.step(50)
    for b, m in enumerate(members):
        single = Simulation(m.problem())
        assert single.step(50)
        np.testing.assert_array_equal(sim.raw()["Y1"][b], single.raw()["Y1"][0])


# 4 is the dashboard's (tests/test_dashboard_numerics.py).

# 5. write_csv holds the whole table as Python floats ----------------------------------------
def test_write_csv_streams_in_chunks(tmp_path):
    n = 100_000
    series = {f"c{i}": np.random.default_rng(i).standard_normal(n) for i in range(24)}
    path = tmp_path / "big.csv"
    tracemalloc.start()
    export.write_csv(path, series)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # one chunk of rows as Python floats and text, not 2.4 M floats (≈ 130 MB before)
    assert peak < 20e6, peak
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_allclose(back, np.column_stack(list(series.values())), rtol=1e-9)
    assert path.read_text().splitlines()[0] == ",".join(series)


# 6. Members with different substep counts share the noise generator's end state -------------
def test_batch_members_with_different_substeps_draw_their_own_noise():
    """Sample and hold faster than 1/dt: a member taking more substeps draws more samples;
    each member's noise must still be its single run's."""
    base = sc.loads("[run]\nduration = 0.05\n[sensors]\nnoise_Y1 = [0.05, 0.05]\nnoise_Y2 = [1.0, 1.0]\n"
                    "sample_rate = 4000.0\n")
    calm = base.edits({"initial.X": [0.0, 0.0], "initial.z": [0.0, 0.0], "run.seed": 1})
    members = [base, calm]  # the paper's transient takes up to 32 substeps, the calm start 1
    sim = Simulation(sc.problem_batch(members), engine="numpy")  # the NumPy engine splits such a step in groups
    mixed = 0
    while sim.t < 0.05 - 1e-9:
        sim.step(1)
        mixed += len(set(sim._k_last.tolist())) > 1
    assert mixed > 0  # the case: steps whose members take different substep counts
    for engine in ("numpy", "numba"):
        on = [m.edits({"numerics.engine": engine}) for m in members]
        trajs = simulate_batch(on[0], on)
        for m, tb in zip(on, trajs):
            single = simulate_scenario(m)
            np.testing.assert_allclose(tb.Y1, single.Y1, rtol=0, atol=1e-12)
            np.testing.assert_allclose(tb.theta_hat, single.theta_hat, rtol=0, atol=1e-10)
