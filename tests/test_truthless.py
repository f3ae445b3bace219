"""Every reader of a recording takes one without truth (a run on a measured log, from
``rollobs estimate LOG --rrd``): it shows what the file has, says in one line what it
lacks, writes no traceback, and exits 0 where it produced something (issue 20, C)."""

import csv

import numpy as np
import pytest
from helpers import ROOT, rollobs

pytestmark = pytest.mark.integration

LOG = ROOT / "tests" / "data" / "synthetic_log.csv"  # 3 s at 1 kHz: its first second is the log here
NOTE = "a recording without truth (a run on a measured log): no θ, X or z"


def one_second_log(path):
    """The sample log's first second (1001 rows) at ``path``."""
    path.write_text("".join(LOG.read_text(encoding="utf-8").splitlines(keepends=True)[:1002]), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def truthless(tmp_path_factory):
    """A 1 s log's estimate recorded as ``estimate --rrd`` writes it (no θ, X, z)."""
    here = tmp_path_factory.mktemp("truthless")
    log = one_second_log(here / "log.csv")
    out = here / "est.rrd"
    _, _, err = rollobs("estimate", log, "--scenario", "paper_mu_split", "--rrd", out, "--quiet")
    assert out.is_file() and "Traceback" not in err, err
    return out


def one_note(err: str, path) -> str:
    """stderr is one line, the note on ``path``; no traceback."""
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"rollobs: note: {path}: {NOTE}; "), lines[0]
    return lines[0]


def test_replay_summary_is_the_estimate_s(truthless):
    code, out, err = rollobs("replay", truthless, "--summary")
    assert code == 0, err
    assert one_note(err, truthless).endswith("the summary of the estimate only")
    assert out.startswith("recording of an estimate on a measured log with 'paper_mu_split': 101 frames")
    assert "final θ̂ = [" in out and "PE level (median after the first 1 s)" in out
    assert "(θ =" not in out  # no true θ to compare with


def test_replay_exports_the_estimate_s_series(truthless, tmp_path):
    x = tmp_path / "x.csv"
    code, _, err = rollobs("replay", truthless, "--export", x)
    assert code == 0, err
    assert one_note(err, truthless).endswith("the series and the summary of the estimate only")
    with open(x, encoding="utf-8") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert len(rows) == 1 + 101
    assert {"t", "theta_hat_1", "vy_hat", "Y1_1", "Y1_hat_1", "pe_level"} <= set(header)
    assert not {"theta_1", "vy", "norm_err", "lyapunov_V"} & set(header)
    npz = tmp_path / "x.npz"
    code, _, err = rollobs("replay", truthless, "--export", npz)
    assert code == 0, err
    one_note(err, truthless)
    with np.load(npz) as f:
        assert f["z_hat"].shape == (101, 2, len(f["xi"])) and "z" not in f and "theta_1" not in f


def test_figures_of_the_estimate_only(truthless, tmp_path):
    figs = tmp_path / "figs"
    code, out, err = rollobs("figures", truthless, "--out", figs, "--formats", "png", "--profile-times", "0.01,0.5")
    assert code == 0, err
    line = one_note(err, truthless)
    assert "figures of the estimate only" in line and "not norms, which need the truth" in line
    names = sorted(p.name for p in figs.iterdir())
    assert names == ["measurements.png", "pe.png", "profiles.png", "states.png", "theta_hat.png"]
    assert sorted(p.rsplit("/", 1)[-1] for p in out.split()) == names


def test_run_from_refuses_in_one_line(truthless, tmp_path):
    x = tmp_path / "again.csv"
    code, out, err = rollobs("run", "--from", truthless, "--quiet", "--export", x)
    assert code == 2 and out == "" and not x.exists()
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith(
        f"rollobs: error: {truthless}: a recording without truth (a run on a measured log) "
        "has no plant to re-simulate; it is a log: `rollobs estimate"
    )


def test_the_file_is_still_a_log(truthless):
    """What ``run --from`` points to works: the recording is a log for ``estimate``."""
    code, out, err = rollobs("estimate", truthless, "--scenario", "paper_mu_split", "--quiet")
    assert "Traceback" not in err and "final θ̂ = [" in out and code in (0, 1)


def test_the_patch_strips_are_magnified_and_read_back_to_the_same_z(truthless, tmp_path):
    """The recording draws the deflection ×k per axle (k a power of two, in the profiles
    property) and the reader divides it out: z exactly as the float32 strips at 1:1 had it."""
    from rollobs_app.io.logs import read_log
    from rollobs_app.io.rrd import read
    from rollobs_app.io.rrd.reader import _Chunks, _stack_profiles
    from rollobs_app.models.vehicle import MODEL
    from rollobs_app.scenario import estimate_log, load, resolve

    rec = read(truthless)
    live = estimate_log(load(resolve("paper_mu_split")), read_log(one_second_log(tmp_path / "log.csv")).measured)
    idx = np.searchsorted(live.t, rec.t - 1e-9)
    np.testing.assert_allclose(live.t[idx], rec.t, atol=1e-12)
    chunks = _Chunks(truthless, None)
    patches = MODEL.patches
    assert list(chunks.prop("profiles")["z_scale"]) == [p.z_scale for p in patches] == [2.0, 4.0]
    for i, axle in enumerate(p.name for p in patches):
        k = patches[i].z_scale
        assert k > 1 and np.log2(k) == int(np.log2(k))
        _, strips = _stack_profiles(chunks, f"profiles/{axle}/z_hat", len(rec.xi))
        z = live.z_hat[idx, i]
        np.testing.assert_array_equal(strips, (-1000.0 * k * z).astype(np.float32))
        np.testing.assert_array_equal(rec.z_hat[:, i], -(-1000.0 * z).astype(np.float32).astype(float) / 1000.0)


def test_a_cut_short_truthless_recording_says_both(truthless, tmp_path):
    """A file without footer: the warning, the note, the summary from its frames."""
    cut = tmp_path / "cut.rrd"
    data = truthless.read_bytes()
    cut.write_bytes(data[: int(0.7 * len(data))])
    code, out, err = rollobs("replay", cut, "--summary")
    assert code == 0 and "Traceback" not in err, err
    warning, note = err.strip().splitlines()
    assert warning.startswith(f"rollobs: warning: {cut}: recording cut short (no footer)")
    assert note.startswith(f"rollobs: note: {cut}: {NOTE}")
    assert "(summary from the recorded frames)\nstatus: truncated (recording cut short" in out
