"""The command line: run, export, summary, errors as one line."""

import tracemalloc

import numpy as np
import pytest
from helpers import ROOT, assert_csv_rows, rollobs, scenario_file, short

from rollobs_app import __version__
from rollobs_app.io import export

pytestmark = pytest.mark.unit

SERIES = (
    "t vy r vy_hat r_hat delta_1 delta_2 ddelta_1 ddelta_2 theta_1 theta_2 theta_hat_1 theta_hat_2 F_y1 F_y2 "
    "F_y1_hat F_y2_hat Y1_1 Y1_2 Y2_1 Y2_2 norm_true norm_hat norm_err pe_level lyapunov_V"
).split()


def test_version():
    out = rollobs("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"rollobs {__version__}"


def test_run_exports_csv_and_npz(tmp_path):
    scen = scenario_file(tmp_path, short(0.5))
    csv, npz = tmp_path / "out.csv", tmp_path / "out.npz"
    out = rollobs("run", scen, "--export", csv, "--quiet")
    assert out.returncode == 0, out.stderr
    assert "final θ̂" in out.stdout and "phase from t = 0.000 s" in out.stdout
    assert_csv_rows(csv, 501, header=SERIES)  # 1 kHz output over 0.5 s
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    np.testing.assert_allclose(np.diff(table[:, 0]), 1e-3, atol=1e-9)
    assert rollobs("run", scen, "--export", npz, "--quiet").returncode == 0
    data = np.load(npz)
    assert data["z"].shape == (501, 2, 51) and data["z_hat"].shape == (501, 2, 51)
    np.testing.assert_allclose(data["vy"], table[:, 1], rtol=1e-9)


def test_summary_and_export_of_the_paper_run(paper_traj, tmp_path):
    from rollobs_app.core.metrics import format_summary, summary
    from rollobs_app.io.export import export

    text = format_summary(summary(paper_traj))
    assert "converged 1." in text and "s after the start (t = 1." in text and "phase from t = 5.000 s" in text
    path = tmp_path / "paper.csv"
    export(paper_traj, path)
    assert_csv_rows(path, 10_001, header=SERIES)


def test_bad_scenario_is_one_line(tmp_path):
    bad = scenario_file(tmp_path, "[vehicle]\nm = -5.0\n", "bad.toml")
    out = rollobs("run", bad, "--quiet")
    assert out.returncode == 2
    assert out.stderr.strip() == f"rollobs: error: {bad}: vehicle.m: must be > 0, got -5.0"
    assert "Traceback" not in out.stderr


def test_unwritable_export_is_one_line(tmp_path):
    out = rollobs("run", scenario_file(tmp_path, short(0.01)), "--export", "/nonexistent/dir/x.csv", "--quiet")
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


def test_write_csv_streams_in_chunks(tmp_path):
    """write_csv holds one chunk of rows as Python floats, not the whole table (it did,
    before a code review found it)."""
    n = 50_000  # 12 chunks
    series = {f"c{i}": np.random.default_rng(i).standard_normal(n) for i in range(24)}
    path = tmp_path / "big.csv"
    tracemalloc.start()
    export.write_csv(path, series)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # one chunk of rows as Python floats and text, not 1.2 M floats (≈ 65 MB before)
    assert peak < 20e6, peak
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_allclose(back, np.column_stack(list(series.values())), rtol=1e-9)
    assert path.read_text().splitlines()[0] == ",".join(series)
