"""Models from Python files (docs/models.md): ``--model FILE.py`` loads a module that
defines ``MODEL``, it runs through run, --rrd and replay, sweep and estimate, a
scenario's or recording's ``[model] path`` alone never runs code, and a file with a
mistake is one line naming the file and the fault."""

from __future__ import annotations

import csv
import re
import shutil

import pytest
from helpers import ROOT, assert_one_line_error, rollobs

from rollobs_app import scenario as sc
from rollobs_app.errors import ModelFileError, RecordingError, ScenarioError
from rollobs_app.models import MODELS, files

EXAMPLE = ROOT / "examples" / "my_model.py"
EXAMPLE_TOML = ROOT / "examples" / "my_model.toml"
SOURCE = EXAMPLE.read_text(encoding="utf-8")


def copy_example(tmp_path, duration: float = 1.0, name: str = "my_model.py"):
    """The example model and its scenario (shortened to ``duration``) in ``tmp_path``."""
    model = tmp_path / name
    model.write_text(SOURCE, encoding="utf-8")
    text = EXAMPLE_TOML.read_text(encoding="utf-8").replace("duration = 12.0", f"duration = {duration}")
    scenario = tmp_path / "s.toml"
    scenario.write_text(text.replace('path = "my_model.py"', f'path = "{name}"'), encoding="utf-8")
    return model, scenario


@pytest.fixture(autouse=True)
def clean_registry():
    """Each test starts with no model file loaded (this process runs them all)."""
    saved = dict(files.LOADED)
    files.LOADED.clear()
    yield
    files.LOADED.clear()
    files.LOADED.update(saved)


def variant(tmp_path, old: str, new: str, name: str = "bad_model.py"):
    """The example model with ``old`` replaced by ``new`` (which must be there)."""
    assert old in SOURCE, old
    path = tmp_path / name
    path.write_text(SOURCE.replace(old, new), encoding="utf-8")
    return path


# --- the example model through the seam ---------------------------------------------------
@pytest.mark.unit
def test_the_example_model_loads_and_its_default_scenario_is_its_own(tmp_path):
    model, _ = copy_example(tmp_path)
    m = sc.load_model(model)
    assert m.name == "belt_block" and m.name not in MODELS and m.sizes == (2, 1, 1)
    s = sc.command_line_scenario(None, str(model))
    assert s.model.path == str(model.resolve()) and s.section == "block" and s.steering.names() == ("belt",)
    assert sc.loads(s.dumps()) == s  # the path travels in the TOML, absolute
    assert f'path = "{model.resolve()}"' in s.dumps() and 'name = "belt_block"' in s.dumps()


@pytest.mark.unit
def test_a_scenarios_model_path_is_relative_to_the_scenario_file(tmp_path):
    sub = tmp_path / "models"
    sub.mkdir()
    model, _ = copy_example(sub)
    (tmp_path / "s.toml").write_text('[model]\npath = "models/my_model.py"\n[run]\nduration = 0.5\n')
    sc.load_model(model)
    s = sc.load(tmp_path / "s.toml")
    assert s.model.path == str(model.resolve()) and s.model.name == "belt_block"


@pytest.mark.unit
def test_a_scenario_naming_a_model_file_runs_no_code_until_the_command_line_names_it(tmp_path):
    model = tmp_path / "loud.py"
    marker = tmp_path / "ran"
    touch = f"open({str(marker)!r}, 'w').close()\n"  # what its import does
    model.write_text(SOURCE.replace("import dataclasses\n", "import dataclasses\n" + touch))
    (tmp_path / "s.toml").write_text('[model]\npath = "loud.py"\n')
    with pytest.raises(ScenarioError) as e:
        sc.load(tmp_path / "s.toml")
    assert "model.path" in str(e.value) and "--model" in str(e.value) and not marker.exists()
    with pytest.raises(ScenarioError, match="--model"):  # nor from TOML text, as a worker or a recording has it
        sc.loads(f'[model]\npath = "{model}"\n')
    assert not marker.exists()
    s = sc.command_line_scenario(str(tmp_path / "s.toml"), str(model))  # named: it runs, once
    assert marker.exists() and s.model.name == "belt_block"


@pytest.mark.unit
def test_the_command_line_must_name_the_file_the_scenario_names(tmp_path):
    model, scenario = copy_example(tmp_path)
    other = tmp_path / "elsewhere"
    other.mkdir()
    twin = other / "my_model.py"
    shutil.copy(model, twin)
    with pytest.raises(ScenarioError, match="model.path names .* not --model"):
        sc.command_line_scenario(str(scenario), str(twin))
    plain = tmp_path / "plain.toml"
    plain.write_text('[model]\nname = "scalar"\n')
    files.forget(str(twin.resolve()))
    with pytest.raises(ScenarioError, match="model.name is 'scalar', but --model .* is the model 'belt_block'"):
        sc.command_line_scenario(str(plain), str(model))


@pytest.mark.unit
def test_a_dashboard_upload_naming_a_model_file_is_refused_even_when_it_is_loaded(tmp_path):
    model, scenario = copy_example(tmp_path)
    s = sc.command_line_scenario(str(scenario), str(model))
    with pytest.raises(RecordingError, match="up.rrd: its model is the model file my_model.py; the dashboard takes no"):
        files.refuse_in_upload(s, "up.rrd", RecordingError)
    files.refuse_in_upload(sc.default("scalar"), "up.rrd", RecordingError)  # a bundled model's: fine


@pytest.mark.unit
def test_a_worker_runs_the_file_from_the_text_its_task_carries(tmp_path):
    """A spawned process (as a cluster's worker) has nothing loaded: the sweep's task
    brings the file's text, and the rows are those of the sweep run here."""
    from rollobs_app.sweep import parse_vary, sweep
    from rollobs_app.sweep.process import ProcessExecutor

    model, scenario = copy_example(tmp_path, duration=0.3)
    base = sc.command_line_scenario(str(scenario), str(model))
    varies = [parse_vary("observer.rho=10:40:lin:2")]
    here = sweep(base, varies, batch_size=1)
    model.write_text("raise RuntimeError('a worker must not read the disk')\n")  # the worker's copy is the text
    there = sweep(base, varies, batch_size=1, executor=ProcessExecutor(workers=1))
    assert repr(here) == repr(there) and [r["status"] for r in here] == ["finished", "finished"]


# --- a model file with a mistake: one line, the file and the fault ------------------------
FAULTS = [
    ("MODEL = Model(", "OTHER = Model(", "defines no MODEL"),
    ("from __future__ import annotations\n", "from __future__ import annotations\ndef broken(:\n", "syntax error"),
    ("Steps = tuple", "raise RuntimeError('no calibration data')\nSteps = tuple", "raised at import (line "),
    ("    system=block_system,\n", "", "missing 1 required positional argument: 'system'"),
    ("        K1=K1,\n", "", "MODEL.system of 1 member(s) of its default parameters failed"),
    ("G2 = -np.ones((B, 1, 1))", "G2 = -np.ones((B, 2, 1))", "G2 has shape"),
    ('"L1": [[0.0], [-20.0]]', '"L1": [[0.0], [20.0]]', "observer.L1: A1 + L1 A2 is not Hurwitz"),
    (
        "Sigma=lambda v: -s_mu * np.abs(v),",
        "Sigma=lambda v: (-s_mu * np.abs(v))[..., None],\n        sigma_diagonal=False,",
        "the characteristics scheme needs a diagonal Sigma",
    ),
    ('name="belt_block"', 'name="scalar"', "MODEL.name 'scalar' is a bundled model's name"),
    ('"lyapunov": {"P": [1.0, 1.0]}', '"lyapunov": {"P": [1.0]}', "lyapunov.P: the belt_block model needs 2"),
    ("patches=(Patch(", "patches=2 * (Patch(", "MODEL.patches has 2 patch(es), the System 1"),
    ('C("F", "K1z", 0,', 'C("F", "K1_z", 0,', "column 'F' reads 'K1_z', which no run has"),
    ('C("w", "X", 1,', 'C("w", "X", 2,', "column 'w': index 2 is outside X's 2 column(s)"),
]


@pytest.mark.integration
@pytest.mark.parametrize("old, new, says", FAULTS, ids=[f[2][:30] for f in FAULTS])
def test_a_model_file_with_a_mistake_is_one_line_naming_the_file_and_the_fault(tmp_path, old, new, says):
    path = variant(tmp_path, old, new)
    assert_one_line_error(rollobs("run", "--model", path, "--quiet"), str(path), says)
    with pytest.raises(ModelFileError, match=re.escape(says)):
        sc.load_model(path)
    assert str(path.resolve()) not in files.LOADED


@pytest.mark.integration
def test_a_model_file_that_is_missing_or_not_a_model_is_one_line(tmp_path):
    assert_one_line_error(rollobs("run", "--model", tmp_path / "none.py"), "none.py", "cannot read the model file")
    (tmp_path / "m.py").write_text("MODEL = 3\n")
    assert_one_line_error(rollobs("run", "--model", tmp_path / "m.py"), "m.py", "MODEL is a int, not a")


# --- the commands ---------------------------------------------------------------------------
@pytest.mark.integration
def test_the_example_runs_records_replays_and_sweeps(tmp_path):
    model, scenario = copy_example(tmp_path, duration=1.0)
    rrd, out = tmp_path / "r.rrd", tmp_path / "r.csv"
    r = rollobs("run", "--model", model, scenario, "--rrd", rrd, "--export", out, "--quiet")
    assert r.returncode == 0 and r.stdout.startswith("status: finished, t = 1 s"), r
    with out.open() as f:
        header = next(csv.reader(f))
    assert header[:5] == ["t", "x", "x_hat", "w", "w_hat"]

    from rollobs_app.io.rrd import info

    stored = info(rrd).toml  # the recording names its model: file and name
    assert f'path = "{model.resolve()}"' in stored and 'name = "belt_block"' in stored

    files.LOADED.clear()  # a new process: nothing loaded
    assert_one_line_error(rollobs("replay", rrd, "--summary"), "r.rrd", str(model.resolve()), "--model")
    r = rollobs("replay", rrd, "--summary", "--model", model)
    assert r.returncode == 0 and "recording of 'belt_block': 101 frames" in r.stdout, r
    assert "status: finished, t = 1 s" in r.stdout

    files.LOADED.clear()  # the file moved (another machine): named on the command line, its model is the recorded one
    moved = tmp_path / "moved"
    moved.mkdir()
    shutil.move(model, moved / "my_model.py")
    assert_one_line_error(rollobs("replay", rrd, "--summary"), "no such file here", "--model")
    r = rollobs("replay", rrd, "--summary", "--model", moved / "my_model.py")
    assert r.returncode == 0 and "recording of 'belt_block'" in r.stdout, r
    r = rollobs("run", "--from", rrd, "--model", moved / "my_model.py", "--quiet")
    assert r.returncode == 0 and r.stdout.startswith("status: finished"), r

    files.LOADED.clear()
    shutil.move(moved / "my_model.py", model)
    table = tmp_path / "sweep.csv"
    r = rollobs("sweep", scenario, "--model", model, "--vary", "observer.rho=10:40:lin:2", "--export", table, "--quiet")
    assert r.returncode == 0 and "2 variations" in r.stdout, r
    with table.open() as f:
        rows = list(csv.DictReader(f))
    assert [row["status"] for row in rows] == ["finished", "finished"] and float(rows[0]["observer.rho"]) == 10


@pytest.mark.integration
def test_the_example_runs_without_a_scenario_and_refuses_one_without_model(tmp_path):
    model, scenario = copy_example(tmp_path)
    assert_one_line_error(rollobs("run", scenario, "--quiet"), "s.toml", "model.path", "--model")
    assert_one_line_error(rollobs("sweep", scenario, "--vary", "run.seed=0:1:lin:2", "--export", tmp_path / "x.csv"))
    r = rollobs("run", "--model", model, "--quiet")  # the model's own default scenario
    assert r.returncode in (0, 1) and r.stdout.startswith("status:"), r


@pytest.mark.integration
def test_estimate_reads_a_log_with_the_model_file(tmp_path):
    model, scenario = copy_example(tmp_path, duration=2.0)
    log = tmp_path / "log.csv"
    assert rollobs("run", "--model", model, scenario, "--export", log, "--quiet").returncode == 0
    files.LOADED.clear()  # a new process
    assert_one_line_error(rollobs("estimate", log, "--scenario", scenario), "--model")
    r = rollobs("estimate", log, "--scenario", scenario, "--model", model, "--quiet")
    assert "final θ̂ = [1.0000]" in r.stdout, r


@pytest.mark.integration
def test_on_a_dask_cluster_the_task_carries_the_model_file(tmp_path):
    """A LocalCluster's worker process loads nothing itself: the sweep's and the logs'
    tasks bring the file's text, and give the rows of a run here."""
    pytest.importorskip("distributed")
    from rollobs_app.sweep import parse_vary, sweep
    from rollobs_app.sweep.cluster import DaskExecutor
    from rollobs_app.sweep.logs import estimate_rows

    model, scenario = copy_example(tmp_path, duration=0.5)
    base = sc.command_line_scenario(str(scenario), str(model))
    log = tmp_path / "log.csv"
    assert rollobs("run", "--model", model, scenario, "--export", log, "--quiet").returncode == 0
    varies = [parse_vary("observer.rho=10:40:lin:2")]
    here = sweep(base, varies, batch_size=1)
    logs = estimate_rows(base, [log, log], max_gap=0.1, window=0.2)
    model.write_text("raise RuntimeError('a worker must not read the disk')\n")
    with DaskExecutor("local", n_workers=1) as ex:
        there = sweep(base, varies, batch_size=1, executor=ex)
        logs_there = estimate_rows(base, [log, log], max_gap=0.1, window=0.2, executor=ex)
    assert repr(here) == repr(there) and [r["status"] for r in there] == ["finished", "finished"]
    assert repr(logs) == repr(logs_there) and logs[0]["theta_hat_1"] > 0


@pytest.mark.integration
def test_figures_of_a_model_files_scenario_and_recording(tmp_path):
    pytest.importorskip("matplotlib")
    model, scenario = copy_example(tmp_path, duration=0.5)
    r = rollobs("figures", scenario, "--model", model, "--out", tmp_path / "a", "--formats", "png")
    assert r.returncode == 0 and (tmp_path / "a" / "theta_hat.png").stat().st_size > 0, r
    rrd = tmp_path / "r.rrd"
    assert rollobs("run", "--model", model, scenario, "--rrd", rrd, "--quiet").returncode == 0
    files.LOADED.clear()
    assert_one_line_error(rollobs("figures", rrd, "--out", tmp_path / "b"), "r.rrd", "--model")
    assert not (tmp_path / "b").exists()
    r = rollobs("figures", rrd, "--model", model, "--out", tmp_path / "b", "--formats", "png")
    assert r.returncode == 0 and (tmp_path / "b" / "norms.png").stat().st_size > 0, r


@pytest.mark.unit
def test_a_model_files_name_without_its_path_says_how_to_name_the_file():
    with pytest.raises(ScenarioError, match=r"unknown model 'belt_block'.*\[model\] path, and --model FILE.py"):
        sc.loads('[model]\nname = "belt_block"\n')


@pytest.mark.integration
def test_a_model_files_function_failing_later_in_a_run_is_one_line(tmp_path):
    """Past the checks on loading: the model's Σ refuses a slip the run reaches later."""
    path = variant(
        tmp_path,
        "    return System(\n",
        "    def sigma(v):\n        if np.any(np.abs(v) > 0.6):\n"
        "            raise ValueError('the slip is off the table')\n"
        "        return -s_mu * np.abs(v)\n\n    return System(\n",
    )
    path.write_text(path.read_text().replace("Sigma=lambda v: -s_mu * np.abs(v),", "Sigma=sigma,"))
    sc.load_model(path)  # the first steps are fine
    err = assert_one_line_error(rollobs("run", "--model", path, "--quiet"), "raised during the run (line ")
    assert str(path.resolve()) in err and err.endswith("ValueError: the slip is off the table")
