"""The command line: run, export, summary, errors as one line."""

import subprocess
import sys

import numpy as np

from conftest import ROOT

from rollobs_app import __version__

SERIES = ("t vy r vy_hat r_hat delta_1 delta_2 ddelta_1 ddelta_2 theta_1 theta_2 theta_hat_1 theta_hat_2 F_y1 F_y2 "
          "F_y1_hat F_y2_hat Y1_1 Y1_2 Y2_1 Y2_2 norm_true norm_hat norm_err pe_level lyapunov_V").split()


def rollobs(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "rollobs_app", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=120)


def short_scenario(tmp_path, duration=0.5, extra=""):
    path = tmp_path / "short.toml"
    path.write_text(f"# short\n[run]\nduration = {duration}\n{extra}")
    return path


def test_version():
    out = rollobs("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"rollobs {__version__}"


def test_run_exports_csv_and_npz(tmp_path):
    scen = short_scenario(tmp_path)
    csv, npz = tmp_path / "out.csv", tmp_path / "out.npz"
    out = rollobs("run", str(scen), "--export", str(csv), "--quiet")
    assert out.returncode == 0, out.stderr
    assert "final θ̂" in out.stdout and "phase from t = 0.000 s" in out.stdout
    header = csv.read_text().splitlines()[0].split(",")
    assert header == list(SERIES)
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert table.shape == (501, len(SERIES))  # 1 kHz output over 0.5 s
    np.testing.assert_allclose(np.diff(table[:, 0]), 1e-3, atol=1e-9)
    assert rollobs("run", str(scen), "--export", str(npz), "--quiet").returncode == 0
    data = np.load(npz)
    assert data["z"].shape == (501, 2, 51) and data["z_hat"].shape == (501, 2, 51)
    np.testing.assert_allclose(data["vy"], table[:, 1], rtol=1e-9)


def test_summary_and_export_of_the_paper_run(paper_traj, tmp_path):
    from rollobs_app.io.export import export
    from rollobs_app.core.metrics import format_summary, summary

    text = format_summary(summary(paper_traj))
    assert "converged at t = 1." in text and "phase from t = 5.000 s" in text
    path = tmp_path / "paper.csv"
    export(paper_traj, path)
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    assert table.shape == (10_001, len(SERIES))


def test_bad_scenario_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nm = -5.0\n")
    out = rollobs("run", str(bad), "--quiet")
    assert out.returncode == 2
    assert out.stderr.strip() == f"rollobs: error: {bad}: vehicle.m: must be > 0, got -5.0"
    assert "Traceback" not in out.stderr


def test_unwritable_export_is_one_line(tmp_path):
    out = rollobs("run", str(short_scenario(tmp_path, 0.01)), "--export", "/nonexistent/dir/x.csv", "--quiet")
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "cannot write" in out.stderr


def test_scenarios_lists_bundled():
    out = rollobs("scenarios")
    assert out.returncode == 0 and "paper_mu_split" in out.stdout and "no_excitation" in out.stdout


def test_installed_command_name():
    """The entry point is declared as `rollobs` (pyproject)."""
    text = (ROOT / "pyproject.toml").read_text()
    assert 'rollobs = "rollobs_app.cli:main"' in text


def test_readme_python_example_runs():
    """The README's Python example is real code that converges."""
    text = (ROOT / "README.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    scope: dict = {}
    exec(compile(code.replace("duration=8.0", "duration=4.0"), "README.md", "exec"), scope)
    traj = scope["traj"]
    assert abs(traj.theta_hat[-1, 0] - 1.5) < 0.05 and traj.norm_err[-1] < 0.01 * traj.norm_err[0]
