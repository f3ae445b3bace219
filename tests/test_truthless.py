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


@pytest.fixture(scope="module")
def truthless(tmp_path_factory):
    """A 1 s log's estimate recorded as ``estimate --rrd`` writes it (no θ, X, z)."""
    here = tmp_path_factory.mktemp("truthless")
    log = here / "log.csv"
    log.write_text("".join(LOG.read_text(encoding="utf-8").splitlines(keepends=True)[:1002]), encoding="utf-8")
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
    assert err.startswith(f"rollobs: error: {truthless}: a recording without truth (a run on a measured log) "
                          "has no plant to re-simulate; it is a log: `rollobs estimate")


def test_the_file_is_still_a_log(truthless):
    """What ``run --from`` points to works: the recording is a log for ``estimate``."""
    code, out, err = rollobs("estimate", truthless, "--scenario", "paper_mu_split", "--quiet")
    assert "Traceback" not in err and "final θ̂ = [" in out and code in (0, 1)
