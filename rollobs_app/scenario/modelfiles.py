"""Model files with their scenarios (docs/models.md): what the command line's
``--model FILE`` does. ``load_model`` runs the file (``models.files.load``) and checks
what only a scenario shows (the observer gain, the scheme, a short run of the model's
default scenario); ``command_line_scenario`` is the scenario a command runs, with the
rule for when a file's code runs: only when the command line names it with ``--model``.
A scenario's ``[model] path`` must then name that same file; a scenario or recording
that names a file the command line did not is refused in one line (``files.find``).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import ModelFileError, ScenarioError
from ..models import Model, files
from ..models.base import LOG_ONLY
from .library import resolve
from .runs import simulate_scenario
from .schema import Scenario, from_dict
from .toml import decode, from_data, load, parse

RUN_STEPS = 20  # the short run of the model's default scenario that ``load_model`` makes

_checked: dict[str, str] = {}  # resolved path → the text whose default scenario ran


def load_model(path: str | Path) -> Model:
    """Run the model file ``path`` and check it with its default scenario; the model
    (kept for ``find``), or ``ModelFileError`` naming the file and the fault."""
    m = files.load(path)
    where = files.resolved(path)
    source = files.LOADED[where].source
    if _checked.get(where) == source:
        return m
    try:
        sc = from_dict({"model": {"path": where}})
        short = sc.edit("run.duration", RUN_STEPS * sc.numerics.dt)
        traj = simulate_scenario(short)
        traj.series()  # the model's columns read from the run's arrays
    except ScenarioError as e:
        files.forget(where)
        raise ModelFileError(f"{path}: its default scenario is refused: {e}") from None
    except Exception as e:  # the model's own functions, in a run
        files.forget(where)
        why = str(e).strip().splitlines()[0] if str(e).strip() else "(no message)"
        raise ModelFileError(
            f"{path}: a short run of its default scenario failed{files.at_line(e, where)}: {type(e).__name__}: {why}"
        ) from None
    unknown = [c for c in m.columns if c.key not in traj.data and c.key not in LOG_ONLY]
    if unknown:
        files.forget(where)
        have = ", ".join(sorted(traj.data))
        raise ModelFileError(f"{path}: column {unknown[0].name!r} reads {unknown[0].key!r}, which no run has ({have})")
    _checked[where] = source
    return m


def command_line_scenario(name_or_path: str | None, model_file: str | None = None) -> Scenario:
    """The scenario a command runs: a bundled name or a TOML file, on the model file
    ``model_file`` if the command line gave ``--model`` (None: the file's model's
    default scenario). Without ``--model``, a scenario whose ``[model] path`` names a
    model file is refused (``files.find``): its code does not run."""
    if model_file is None:
        if name_or_path is None:
            raise ScenarioError("give a scenario (or --model FILE.py for its model's default scenario)")
        return load(resolve(name_or_path))
    m = load_model(model_file)
    where = files.resolved(model_file)
    if name_or_path is None:
        return from_dict({"model": {"path": where}})
    path = resolve(name_or_path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read: {e.strerror}") from None
    plain = parse(decode(data, path), str(path), path.parent)
    table = plain.get("model", {})
    if isinstance(table, dict):
        named = table.get("path")
        if named is None:
            if table.get("name", m.name) != m.name:
                raise ScenarioError(
                    f"{path}: model.name is {table['name']!r}, but --model {model_file} is the model {m.name!r}"
                )
            plain["model"] = {**table, "path": where}
        elif isinstance(named, str) and files.resolved(named) != where:
            raise ScenarioError(f"{path}: model.path names {named}, not --model {model_file}")
    return from_data(plain, str(path))
