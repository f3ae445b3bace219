"""The paper's figures: PNG + SVG from a recording or a scenario; the optional extra."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import ROOT

from rollobs_app.cli import main
from rollobs_app.io import figures
from rollobs_app.io.rrd import read

pytestmark = pytest.mark.unit

GOLDEN = ROOT / "tests" / "data" / "golden_1s.rrd"
NAMES = ("theta_hat", "norms", "profiles")


def png_pixels(path):
    from matplotlib.image import imread

    return imread(path)


def test_draw_from_a_recording(tmp_path):
    traj = read(GOLDEN)
    paths = figures.draw(traj, tmp_path / "figs", profile_times=[0.01, 0.5, 1.0])
    assert sorted(p.name for p in paths) == sorted(f"{n}.{f}" for n in NAMES for f in ("png", "svg"))
    for p in paths:
        data = p.read_bytes()
        if p.suffix == ".png":
            assert data[:8] == b"\x89PNG\r\n\x1a\n"
            img = png_pixels(p)
            assert img.shape[0] > 300 and img.shape[1] > 600
            assert img[..., :3].std() > 0.05  # drawn, not blank
        else:
            assert b"<svg" in data[:400]
    # the θ̂ figure carries both the truth and the estimate of each axle: 4 lines
    fig = figures.theta_figure(traj)
    lines = [ln for ax in fig.axes for ln in ax.get_lines() if len(ln.get_xdata()) == len(traj.t)]
    assert len(lines) == 4
    np.testing.assert_array_equal(lines[1].get_ydata(), traj.theta_hat[:, 0])
    # the norms figure stops at t = 2 s (here the run is 1 s: all of it)
    ax = figures.norms_figure(traj).axes[0]
    assert [ln.get_label() for ln in ax.get_lines()] == [
        r"$\|(X, z)\|$",
        r"$\|(\hat X, \hat z)\|$",
        r"$\|(\tilde X, \tilde z)\|$",
    ]


def test_norms_stop_at_two_seconds():
    from types import SimpleNamespace

    t = np.linspace(0, 5, 501)
    traj = SimpleNamespace(t=t, norm_true=np.ones_like(t), norm_hat=np.ones_like(t), norm_err=np.exp(-t), scenario=None)
    ax = figures.norms_figure(traj).axes[0]
    assert max(ln.get_xdata().max() for ln in ax.get_lines()) == pytest.approx(2.0)


def test_profile_times_pick_the_nearest_samples():
    traj = read(GOLDEN)
    inside, outside = figures.split_profile_times(traj, [0.01, 1.0, 5.5])
    assert inside == [0.01, 1.0] and outside == [5.5]
    fig = figures.profiles_figure(traj, inside)
    top_left = fig.axes[0]
    assert top_left.get_title() == "t = 0.01 s"
    np.testing.assert_allclose(top_left.get_lines()[0].get_ydata(), 1000 * traj.z[1, 0])


def test_cli_figures_from_a_scenario(tmp_path, capsys):
    scen = tmp_path / "short.toml"
    scen.write_text("[run]\nduration = 0.3\n")
    out = tmp_path / "out"
    assert main(["figures", str(scen), "--out", str(out), "--quiet", "--formats", "png"]) == 0
    captured = capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == ["norms.png", "profiles.png", "theta_hat.png"]
    assert "profile time 1 s is outside the run" in captured.err and "5.5" in captured.err


def test_cli_figures_bad_input_is_one_line(tmp_path, capsys):
    def err(argv):
        assert main(argv) == 2
        text = capsys.readouterr().err.strip()
        assert len(text.splitlines()) == 1 and text.startswith("rollobs: error: ")
        return text

    assert "--profile-times" in err(["figures", str(GOLDEN), "--out", str(tmp_path), "--profile-times", "a,b"])
    assert "unknown format 'gif'" in err(["figures", str(GOLDEN), "--out", str(tmp_path), "--formats", "gif"])
    assert "no such file" in err(["figures", str(tmp_path / "x.rrd"), "--out", str(tmp_path)])


def test_without_matplotlib_says_how_to_get_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib → ImportError
    with pytest.raises(figures.FiguresError, match=r"pip install 'rollobs\[plot\]'"):
        figures.draw(read(GOLDEN), tmp_path)
    assert main(["figures", str(GOLDEN), "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "rollobs: error: figures need matplotlib: pip install 'rollobs[plot]'"
    assert not (tmp_path / "f").exists()


def test_figures_from_a_cut_short_recording(tmp_path, capsys):
    """A file without footer (a killed run): drawn as far as it goes, with the warning."""
    data = GOLDEN.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: int(0.7 * len(data))])
    out = tmp_path / "out"
    assert main(["figures", str(cut), "--out", str(out), "--formats", "png", "--profile-times", "0.01,0.3"]) == 0
    captured = capsys.readouterr()
    assert captured.err.startswith("rollobs: warning: ") and "cut short (no footer): read up to t =" in captured.err
    assert sorted(p.name for p in out.iterdir()) == ["norms.png", "profiles.png", "theta_hat.png"]
