"""`rollobs estimate`: the estimator and observer on measurement logs (docs/logs.md).
The round trip through `run --export`, every bad-log case in one line, many logs."""

import csv

import numpy as np
import pytest
from helpers import ROOT, rollobs, scenario_file, short

from rollobs_app import scenario as sc
from rollobs_app.core.measured import Measured
from rollobs_app.core.problem import Event
from rollobs_app.io.logs import LogError, read_log

HEADER = "t,delta_1,delta_2,Y1_1,Y1_2,Y2_1,Y2_2"
SAMPLE = ROOT / "tests" / "data" / "synthetic_log.csv"  # 3 s, noisy, at 1 kHz


def table(path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}


def scenario(tmp_path, name="paper_mu_split", duration=3.0, **edits):
    """The bundled scenario ``name`` for ``duration`` s (the sample log's 3 s), and its file."""
    s = short(duration, base=name, edits=edits)
    return s, scenario_file(tmp_path, s, f"{name}.toml")


@pytest.mark.unit
def test_measured_interpolates_linearly_and_holds_at_the_ends():
    t = np.array([0.0, 0.5, 2.0])
    m = Measured(t=t, U=np.c_[t, -t], Y1=np.c_[1 + t, 2 * t], Y2=np.c_[3 * t, t * 0])
    Y1, Y2 = m.read(1.25)
    assert Y1.tolist() == [[2.25, 2.5]] and Y2.tolist() == [[3.75, 0.0]]
    U, rate = m.inputs(1.0)
    assert U.tolist() == [[1.0, -1.0]] and rate.tolist() == [[1.0, -1.0]]
    assert m.read(-1.0)[0].tolist() == [[1.0, 0.0]] and m.read(5.0)[0].tolist() == [[3.0, 4.0]]
    with pytest.raises(ValueError, match="increasing"):
        Measured(t=np.array([0.0, 0.0]), U=np.zeros((2, 2)), Y1=np.zeros((2, 2)), Y2=np.zeros((2, 2)))


@pytest.mark.unit
def test_round_trip_through_run_export_reproduces_theta_hat_and_x_hat(tmp_path):
    """A run's export, given back as a log, gives its θ̂ and X̂ again, up to what the
    log's sampling loses; logged at every step (2 kHz) rather than 1 kHz, the θ̂
    difference shrinks by more than 3× (the log's sampling is the limit)."""
    s, path = scenario(tmp_path)
    log = tmp_path / "log.csv"
    assert rollobs("run", str(path), "--export", str(log), "--quiet")[0] == 0
    code, out, err = rollobs(
        "estimate", str(log), "--scenario", str(path), "--export", str(tmp_path / "e.csv"), "--quiet"
    )
    assert code in (0, 1) and err == "" and "final θ̂" in out and "PE level" in out
    run, est = table(log), table(tmp_path / "e.csv")
    assert not {"vy", "theta_1", "norm_err", "lyapunov_V"} & set(est)  # no truth without a plant
    assert np.array_equal(run["t"], est["t"])
    late = run["t"] >= 0.5
    d_theta = max(np.abs(run[k] - est[k])[late].max() for k in ("theta_hat_1", "theta_hat_2"))
    d_x = max(np.abs(run[k] - est[k])[late].max() for k in ("vy_hat", "r_hat"))
    assert d_theta <= 2e-3 and d_x <= 1e-5, (d_theta, d_x)
    fine = s.edits({"run.output_rate": 2000.0})
    tr = sc.simulate_scenario(fine)
    e = sc.estimate_log(fine, Measured(t=tr.t, U=tr.U, Y1=tr.Y1, Y2=tr.Y2))
    d_fine = np.abs(tr.theta_hat - e.theta_hat)[tr.t >= 0.5].max()
    assert d_fine < d_theta / 3, (d_fine, d_theta)


@pytest.mark.unit
def test_round_trip_on_noisy_sensors(tmp_path):
    """Noisy measurements logged at every step: the estimate sees what the run's
    observer saw, and θ̂ agrees to 1e-4 of its size from t = 0.5 s on."""
    s = sc.load(sc.resolve("noisy_sensors")).edits({"run.duration": 2.0, "run.output_rate": 2000.0})
    tr = sc.simulate_scenario(s)
    e = sc.estimate_log(s, Measured(t=tr.t, U=tr.U, Y1=tr.Y1, Y2=tr.Y2))
    late = tr.t >= 0.5
    d = np.abs(tr.theta_hat - e.theta_hat)[late].max()
    scale = np.abs(tr.theta_hat[late]).max()
    assert d <= 1e-4 * scale, d  # measured 1.2e-6 of 1.44


@pytest.mark.unit
def test_no_excitation_is_not_identifiable(tmp_path):
    s, path = scenario(tmp_path, "no_excitation")
    log = tmp_path / "log.csv"
    assert rollobs("run", str(path), "--export", str(log), "--quiet")[0] == 0
    code, out, _ = rollobs("estimate", str(log), "--scenario", str(path), "--quiet")
    assert code == 1 and "status: not identifiable" in out and "does not excite the tyres" in out
    pe = float(out.split("PE level (median after the first 1 s): ")[1].split(",")[0])
    lax = tmp_path / "lax.toml"  # the limit is the scenario's run.pe_threshold
    lax.write_text(s.edits({"run.pe_threshold": pe / 2}).dumps())
    code, out, _ = rollobs("estimate", str(log), "--scenario", str(lax), "--quiet")
    assert "not identifiable" not in out and "does not excite" not in out


def write(tmp_path, name, text: str | bytes):
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


ROWS = "\n".join(f"{i * 1e-3:g},0.01,0,5.2,7.28,-3000,-9000" for i in range(6))
BAD = [
    ("latin1.csv", HEADER.encode() + b"\n0,0,0,1,1,1,1\n\xe9\n", "not a text CSV (byte"),
    ("binary.csv", b"\x00\x01\x02garbage", "not a text CSV"),
    ("empty.csv", b"", "empty file"),
    ("no_y2.csv", "t,delta_1,delta_2,Y1_1,Y1_2\n0,0,0,1,1\n1,0,0,1,1\n", "no column Y2_1, Y2_2 (Y2 cannot be derived"),
    ("unit.csv", HEADER.replace("Y1_1", "Y1_1 [km/h]") + "\n" + ROWS, "column 'Y1_1 [km/h]': the unit must be m/s"),
    ("word.csv", HEADER + "\n" + ROWS.replace("5.2", "abc", 1), "row 2, column Y1_1: 'abc' is not a number"),
    ("fields.csv", HEADER + "\n0,0,0\n" + ROWS, "row 2: 3 fields, the header has 7"),
    (
        "back.csv",
        HEADER + "\n" + ROWS.replace("0.003,", "0.0005,"),
        "row 5, column t: t = 0.0005 s does not come after",
    ),
    ("no_t.csv", HEADER + "\n" + ROWS.replace("0.002,", "nan,"), "row 4, column t: no time"),
    (
        "gap.csv",
        HEADER + "\n" + "\n".join(f"{i * 0.01:g},0,0,{'nan' if 2 <= i <= 8 else 1},1,1,1" for i in range(12)),
        "rows 4–10, column Y1_1: a gap of 0.08 s (the longest bridged is 0.05 s)",
    ),
    (
        "start.csv",
        HEADER + "\n" + ",".join(["0"] * 6) + ",\n" + ROWS[ROWS.index("\n") + 1 :],
        "row 2, column Y2_2: the log starts without a value",
    ),
    ("one.csv", HEADER + "\n0,0,0,1,1,1,1\n", "1 samples; a log needs at least two"),
    (
        "one_rate.csv",
        HEADER + ",ddelta_1\n" + "\n".join(r + ",0" for r in ROWS.splitlines()),
        "column ddelta_1 without ddelta_2: give every input's rate or none",
    ),
    (
        "rate_unit.csv",
        HEADER + ",ddelta_1 [rad],ddelta_2\n" + "\n".join(r + ",0,0" for r in ROWS.splitlines()),
        "column 'ddelta_1 [rad]': the unit must be rad/s",
    ),
]


@pytest.mark.unit
@pytest.mark.parametrize("name,content,message", BAD, ids=[b[0] for b in BAD])
def test_a_bad_log_is_one_line(tmp_path, name, content, message):
    path = write(tmp_path, name, content)
    with pytest.raises(LogError) as e:
        read_log(path)
    assert message in str(e.value) and str(path) in str(e.value) and "\n" not in str(e.value)
    code, out, err = rollobs("estimate", str(path), "--scenario", "paper_mu_split", "--quiet")
    assert code == 2 and out == "" and err.count("\n") == 1 and message in err


@pytest.mark.unit
def test_short_gaps_are_held_and_a_cut_row_dropped_with_warnings(tmp_path):
    rows = [f"{i * 0.01:g},0,0,{'' if i in (3, 4) else 1 + i},1,1,1" for i in range(8)]
    path = write(
        tmp_path,
        "held.csv",
        "t [s],delta_1,delta_2,Y1_1 [m/s],Y1_2,Y2_1 [m/s^2],Y2_2,extra\n"
        + "\n".join(r + ",x" for r in rows)
        + "\n0.08,0,0",
    )
    log = read_log(path)
    assert log.measured.Y1[:, 0].tolist() == [1, 2, 3, 3, 3, 6, 7, 8]
    assert len(log.notes) == 2 and "row 10 is incomplete" in log.notes[0] and "Y1_1: 2 missing" in log.notes[1]


@pytest.mark.unit
def test_many_logs_give_one_row_each_and_a_bad_one_is_a_row(tmp_path):
    _, path = scenario(tmp_path)
    good = tmp_path / "good.csv"
    assert rollobs("run", str(path), "--export", str(good), "--quiet")[0] == 0
    flat = write(tmp_path, "flat.csv", HEADER + "\n" + ROWS)
    bad = write(tmp_path, "bad.csv", b"\x00")
    out_table = tmp_path / "table.csv"
    code, out, err = rollobs(
        "estimate", str(good), str(bad), str(flat), "--scenario", str(path), "--summary", str(out_table)
    )
    assert code == 1 and err.count("rollobs: error:") == 1 and "bad.csv" in err
    with open(out_table, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["log"] for r in rows] == [str(good), str(bad), str(flat)]
    assert [r["status"] for r in rows][:2] == ["not settled" if rows[0]["settled_at"] == "" else "ok", "unreadable"]
    single = rollobs("estimate", str(good), "--scenario", str(path), "--quiet")[1]
    assert f"{float(rows[0]['theta_hat_1']):.4f}" in single
    assert rollobs("estimate", str(good), str(flat), "--scenario", str(path), "--export", "x.csv")[0] == 2


@pytest.mark.unit
def test_the_shipped_synthetic_log_is_what_its_script_writes_and_gives_theta(tmp_path):
    """tests/data/synthetic_log.csv (synthetic: the paper's run with sensor noise, 3 s):
    rewritten by its script to the byte, and θ̂ ends within 2 % of the θ it was made with."""
    import importlib.util
    from pathlib import Path

    from rollobs_app.io.export import write_csv

    data = Path(__file__).resolve().parent / "data"
    spec = importlib.util.spec_from_file_location("make_sample_log", data / "make_sample_log.py")
    make = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make)
    write_csv(tmp_path / "again.csv", make.sample_series())
    assert (tmp_path / "again.csv").read_bytes() == (data / "synthetic_log.csv").read_bytes()
    code, out, _ = rollobs("estimate", str(data / "synthetic_log.csv"), "--scenario", "paper_mu_split", "--quiet")
    assert code == 0 and "status: ok" in out
    final = [float(x) for x in out.split("final θ̂ = [")[1].split("]")[0].split(",")]
    assert np.allclose(final, [1.2, 0.8], rtol=0.02), final


@pytest.mark.integration
def test_many_logs_on_a_local_dask_cluster_give_the_local_rows(tmp_path):
    pytest.importorskip("distributed")
    _, path = scenario(tmp_path, duration=1.0)
    logs = []
    for seed in (1, 2):
        s = sc.load(path).edits({"run.seed": seed, "sensors.noise_Y1": [0.01, 0.01]})
        scen = tmp_path / f"s{seed}.toml"
        scen.write_text(s.dumps())
        logs.append(tmp_path / f"log{seed}.csv")
        assert rollobs("run", str(scen), "--export", str(logs[-1]), "--quiet")[0] == 0
    logs.append(write(tmp_path, "bad.csv", b"\x00"))
    args = [*map(str, logs), "--scenario", str(path), "--quiet"]
    here, there = tmp_path / "here.csv", tmp_path / "there.csv"
    assert rollobs("estimate", *args, "--summary", str(here))[0] == 1
    code, _, err = rollobs("estimate", *args, "--summary", str(there), "--dask", "local")
    assert code == 1 and "bad.csv" in err
    assert there.read_bytes() == here.read_bytes()


@pytest.mark.unit
def test_run_export_has_the_exact_steering_rates_and_derived_ones_are_second_order(tmp_path):
    """`run --export` writes dδ/dt of the scenario's signal exactly (with a steering edit
    mid-run); a log without them derives them by central differences: on the paper's
    run at 1 kHz within 2e-7 rad/s inside (second order: halving the rate ×4 the error),
    1.6e-4 rad/s at the two ends (one-sided), of rates up to 0.14 rad/s."""
    s, path = scenario(tmp_path)
    log = tmp_path / "log.csv"
    assert rollobs("run", str(path), "--export", str(log), "--quiet")[0] == 0
    c = table(log)
    front = s.steering.front
    w, A = np.array(front.omega), np.array(front.amplitude)
    phase = np.r_[front.phase, np.zeros(len(w) - len(front.phase))]
    exact = (A * w * np.cos(np.outer(c["t"], w) + phase)).sum(axis=1)
    np.testing.assert_allclose(c["ddelta_1"], exact, rtol=1e-9, atol=1e-15)  # the CSV's 10 digits
    assert np.all(c["ddelta_2"] == 0.0)
    given = read_log(log).measured.U_rate
    np.testing.assert_array_equal(given[:, 0], c["ddelta_1"])
    errors = []
    for every in (1, 2):
        t, U = c["t"][::every], np.c_[c["delta_1"], c["delta_2"]][::every]
        derived = Measured(t=t, U=U, Y1=U, Y2=U).U_rate
        err = np.abs(derived[:, 0] - c["ddelta_1"][::every])
        errors.append(err[1:-1].max())
        if every == 1:
            assert err[1:-1].max() < 2e-7 and max(err[0], err[-1]) < 1.6e-4
    assert 3.5 < errors[1] / errors[0] < 4.5  # second order
    # an edit of the steering mid-run, ramped over steering.ramp: the exported rate is the
    # derivative of the run's own angle through the ramp (central differences at 1 kHz,
    # away from the ramp's two ends, where dδ/dt has a kink), and 0 after it
    sc_ = sc.load(path).edits({"run.output_rate": 1000.0})
    ev = [
        Event(
            1.0,
            round(1.0 / sc_.numerics.dt),
            "steering.front",
            {"kind": "sines", "amplitude": [], "omega": [], "offset": 0.0},
        )
    ]
    traj = sc.simulate_scenario(sc_, events=ev)
    end = 1.0 + sc_.steering.ramp
    after = traj.t > end + 1e-9
    assert np.all(traj.U_rate[after] == 0.0) and np.all(traj.U[after] == 0.0)
    inside = (traj.t > 1.0 + 1.5e-3) & (traj.t < end - 1.5e-3)
    du = np.gradient(traj.U[:, 0], traj.t)
    assert np.abs(du[inside] - traj.U_rate[inside, 0]).max() < 1e-4
    assert np.abs(traj.U_rate[inside, 0]).max() > 0.2  # the ramp: 0.038 rad in 0.2 s
    assert np.abs(np.diff(traj.U[:, 0])).max() < 1e-3  # no step in δ


@pytest.mark.integration
def test_estimate_records_without_truth_and_a_recording_is_a_log(tmp_path):
    """--rrd records the estimate's series (θ̂, X̂, ẑ, Y, the predicted Ŷ), none of the
    truth's, equal to its export at the recording's rate; that file, and a run's own
    recording, are logs for `rollobs estimate` and for the dashboard's playback."""
    from rollobs_app.dashboard.playback import Playback
    from rollobs_app.io import rrd

    sample = ROOT / "tests" / "data" / "synthetic_log.csv"
    out, exp = tmp_path / "e.rrd", tmp_path / "e.csv"
    code, text, err = rollobs(
        "estimate", str(sample), "--scenario", "paper_mu_split", "--rrd", str(out), "--export", str(exp), "--quiet"
    )
    assert code == 0 and err == ""
    traj = rrd.read(out)
    assert rrd.info(out).properties["truth"] is False
    assert not {"theta", "X", "z", "norm_err", "pose"} & set(traj.data) and {"Y1_hat", "z_hat"} <= set(traj.data)
    c = table(exp)
    assert {"Y1_hat_1", "Y2_hat_2"} <= set(c) and "theta_1" not in c
    full = sc.estimate_log(sc.load(sc.resolve("paper_mu_split")), read_log(sample).measured)
    every = round(len(full.t) / len(traj.t))  # the export's 1 kHz, the recording's 100 Hz
    np.testing.assert_array_equal(traj.t, full.t[::every])
    for key in ("theta_hat", "X_hat", "Y1_hat", "Y2_hat"):
        np.testing.assert_array_equal(traj.data[key], full.data[key][::every], err_msg=key)
    pb = Playback(traj, "e.rrd")
    pb.pause()
    assert not pb.snapshot().truth and pb.snapshot().t_change is None
    code, text, err = rollobs("estimate", str(out), "--scenario", "paper_mu_split", "--quiet")
    assert code in (0, 1) and "final θ̂" in text
    # a run's own recording (100 Hz) as a log: the run's θ̂ again, to 5e-3 from 1 s after
    # the jump at 5 s (measured 3.2e-3; at the export's 1 kHz it is 3.8e-3 over the whole run)
    s, path = scenario(tmp_path, duration=10.0)
    run_rrd = tmp_path / "run.rrd"
    assert rollobs("run", str(path), "--rrd", str(run_rrd), "--quiet")[0] == 0
    ran = rrd.read(run_rrd)
    e = sc.estimate_log(s, read_log(run_rrd).measured)
    late = ran.t >= 6.0
    assert np.abs(e.theta_hat[np.searchsorted(e.t, ran.t[late])] - ran.theta_hat[late]).max() < 5e-3


@pytest.mark.integration
def test_estimate_runs_the_observer_variants_on_the_log(tmp_path):
    """A scenario's variants run on the log beside the main observer: a summary each, their
    estimates in suffixed columns (the predicted Ŷ too), and in the recording their θ̂,
    equal to the export at the recording's rate."""
    from rollobs_app.io import rrd

    s, path = scenario(tmp_path, **{"observer.variant": [{"name": "Γ ×10", "Gamma": [5e4, 5e4]}]})
    out, rec = tmp_path / "est.csv", tmp_path / "est.rrd"
    code, said, _ = rollobs(
        "estimate", str(SAMPLE), "--scenario", str(path), "--export", str(out), "--rrd", str(rec), "--quiet"
    )
    assert code in (0, 1) and "observer variant 'Γ ×10':" in said and said.count("final θ̂") == 2
    c = table(out)
    own = sc.estimate_log(s.variants()[0][1], read_log(SAMPLE).measured)
    np.testing.assert_allclose(c["theta_hat_1__Γ_10"], own.theta_hat[:, 0], rtol=1e-9)  # the CSV's 10 digits
    assert "Y1_hat_1__Γ_10" in c and "norm_err__Γ_10" not in c  # no truth on a log
    got = rrd.read(rec)
    idx = np.searchsorted(own.t, got.t - 1e-9)
    np.testing.assert_array_equal(got.variants["Γ ×10"].theta_hat, own.theta_hat[idx])
