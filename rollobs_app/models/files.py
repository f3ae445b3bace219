"""Models from Python files (docs/models.md): a module that defines ``MODEL = Model(...)``,
written against the seam (``base``), run with no change to rollobs.

Loading a file runs its code, so only the command line does it (``--model FILE``):
``load`` executes the file, checks what a ``Model`` must give (``check``) and keeps it
here, under its resolved path. A scenario's ``[model] path`` only *names* a model
file: ``find`` gives the model of a file loaded before, and refuses one that is not,
so no scenario, recording or upload ever runs code by itself. A worker of a cluster
gets the file's text with its task (``shipped``, ``install``): the code the command
line named, nothing read from the worker's disk.
"""

from __future__ import annotations

import dataclasses
import hashlib
import sys
import traceback
import types
from pathlib import Path

import numpy as np

from ..core.system import System
from ..errors import InvalidField, ModelFileError
from .base import FrictionTable, InputsTable, Model


@dataclasses.dataclass(frozen=True)
class Loaded:
    """A model file once loaded: its path, its text (for workers) and its model."""

    path: str  # resolved, absolute
    source: str
    model: Model

    @property
    def sha(self) -> str:
        return hashlib.sha256(self.source.encode()).hexdigest()


LOADED: dict[str, Loaded] = {}  # resolved path → the file loaded from it


def resolved(path: str | Path) -> str:
    return str(Path(path).expanduser().resolve())


def load(path: str | Path) -> Model:
    """Execute the model file ``path``, check its ``MODEL`` and keep it (``find``);
    ``ModelFileError``, one line naming the file and the fault, if it is not one.
    The same file loaded again (same text) is not run again."""
    where = resolved(path)
    try:
        data = Path(where).read_bytes()
    except OSError as e:
        raise ModelFileError(f"{path}: cannot read the model file: {e.strerror}") from None
    try:
        source = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ModelFileError(f"{path}: the model file is not UTF-8 text") from None
    return install(where, source, shown=str(path))


def install(path: str, source: str, shown: str | None = None) -> Model:
    """The model of ``source`` (the text of the model file at ``path``), executed and
    checked once, and kept under ``path``. A cluster's worker calls it with the text its
    task carries (``shipped``)."""
    shown = shown or path
    kept = LOADED.get(path)
    if kept is not None and kept.source == source:
        return kept.model
    if Path(path).suffix != ".py":
        raise ModelFileError(f"{shown}: a model file is a Python file (.py)")
    model = check(execute(path, source, shown), shown, path)
    for other in LOADED.values():
        if other.path != path and other.model.name == model.name:
            raise ModelFileError(
                f"{shown}: its model is called {model.name!r}, as the model file {other.path} loaded before"
            )
    LOADED[path] = Loaded(path, source, model)
    return model


def forget(path: str) -> None:
    """Drop a loaded file (one that failed a check made with its scenario)."""
    LOADED.pop(path, None)


def execute(path: str, source: str, shown: str) -> object:
    """The ``MODEL`` that running ``source`` as a module defines."""
    try:
        code = compile(source, path, "exec")
    except SyntaxError as e:
        raise ModelFileError(f"{shown}: line {e.lineno}: syntax error: {e.msg}") from None
    digest = hashlib.sha256(source.encode()).hexdigest()[:12]
    name = f"rollobs_model_file_{Path(path).stem.replace('-', '_')}_{digest}"
    module = types.ModuleType(name)
    module.__file__ = path
    sys.modules[name] = module  # dataclasses and type hints look their module up there
    try:
        exec(code, module.__dict__)
    except Exception as e:
        sys.modules.pop(name, None)
        why = f"{type(e).__name__}: {first_line(e)}"
        raise ModelFileError(f"{shown}: raised at import{at_line(e, path)}: {why}") from None
    if "MODEL" not in module.__dict__:
        sys.modules.pop(name, None)
        raise ModelFileError(f"{shown}: defines no MODEL (a rollobs_app.models.base.Model)")
    return module.__dict__["MODEL"]


def first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else "(no message)"


def at_line(e: BaseException, path: str) -> str:
    """`` (line N)``: the last line of the model file in ``e``'s traceback ('' if none)."""
    lines = [f.lineno for f in traceback.extract_tb(e.__traceback__) if f.filename == path]
    return f" (line {lines[-1]})" if lines else ""


def check(model: object, shown: str, path: str = "") -> Model:
    """``model`` as a ``Model`` of the class, or ``ModelFileError`` naming the fault.
    What needs a scenario (the observer gain, the scheme, a run) is checked in the
    scenario layer (``scenario.modelfiles``)."""
    from . import MODELS

    def fault(what: str) -> ModelFileError:
        return ModelFileError(f"{shown}: {what}")

    if not isinstance(model, Model):
        raise fault(f"MODEL is a {type(model).__name__}, not a rollobs_app.models.base.Model")
    m = model
    if not isinstance(m.name, str) or not m.name.isidentifier():
        raise fault(f"MODEL.name must be a name (letters, digits, _), got {m.name!r}")
    if m.name in MODELS:
        raise fault(f"MODEL.name {m.name!r} is a bundled model's name; give it another")
    if not isinstance(m.section, str) or not m.section.isidentifier():
        raise fault(f"MODEL.section must be a TOML table's name, got {m.section!r}")
    tables = (("params", m.params, None), ("friction", m.friction, FrictionTable), ("inputs", m.inputs, InputsTable))
    for what, cls, base in tables:
        if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
            raise fault(f"MODEL.{what} must be a dataclass, got {cls!r}")
        if base is not None and not issubclass(cls, base):
            raise fault(f"MODEL.{what} must subclass models.base.{base.__name__}")
    try:
        params, friction, inputs = m.params(), m.friction(), m.inputs()
    except Exception as e:
        raise fault(f"its tables' defaults are refused: {type(e).__name__}: {first_line(e)}") from None
    if not callable(m.system):
        raise fault("MODEL.system must be a function: a list of parameters → one System")
    systems = []
    for batch in ([params], [params, params]):
        try:
            s = m.system(batch)
        except Exception as e:
            raise fault(
                f"MODEL.system of {len(batch)} member(s) of its default parameters failed{at_line(e, path)}: "
                f"{type(e).__name__}: {first_line(e)}"
            ) from None
        if not isinstance(s, System):
            raise fault(f"MODEL.system gave a {type(s).__name__}, not a rollobs_app.core.system.System")
        systems.append(s)
    one, two = systems
    if (two.A1.shape[0] if two.A1.ndim == 3 else None) != 2:
        raise fault(f"MODEL.system of 2 members must give arrays with a leading batch axis of 2, A1 is {two.A1.shape}")
    nX, nz, nU = one.nX, one.nz, one.G2.shape[-1]
    checks = (
        (len(dataclasses.fields(friction)), nz, "MODEL.friction has {} theta field(s), the System {} patch(es)"),
        (len(inputs.names()), nU, "MODEL.inputs has {} input(s), the System {} (G2's columns)"),
        (len(m.patches), nz, "MODEL.patches has {} patch(es), the System {}"),
    )
    for got, want, text in checks:
        if got != want:
            raise fault(text.format(got, want))
    try:
        lengths = np.asarray(m.patch_lengths(params), float)
    except Exception as e:
        raise fault(f"MODEL.patch_lengths failed: {type(e).__name__}: {first_line(e)}") from None
    if lengths.shape != (nz,) or not np.all(lengths > 0):
        raise fault(f"MODEL.patch_lengths must give {nz} positive length(s), got {lengths.tolist()}")
    for c in m.columns:
        width = {"X": nX, "X_hat": nX, "U": nU, "U_rate": nU}.get(c.key, nz)
        if c.index is not None and not 0 <= c.index < width:
            raise fault(f"column {c.name!r}: index {c.index} is outside {c.key}'s {width} column(s)")
    for key in ("states", "inputs", "forces"):
        if key not in m.views:
            raise fault(f"MODEL.views has no {key!r} (what the recording's {key} view shows)")
    return m


def find(path: str, name: str | None = None) -> tuple[Model, str]:
    """The model of the model file at ``path`` loaded before (``load``) and its resolved
    path; else the one loaded file whose model is called ``name`` (a recording's file
    since moved: the command line named it). ``InvalidField`` on ``path`` otherwise:
    rollobs never runs a file only a scenario names."""
    where = resolved(path)
    if where in LOADED:
        return LOADED[where].model, where
    same = [f for f in LOADED.values() if f.model.name == name]
    if name is not None and len(same) == 1:
        return same[0].model, same[0].path
    there = "" if Path(where).is_file() else " (and there is no such file here)"
    raise InvalidField(
        "path",
        f"{path} is a model file{there}: rollobs runs a model file's code only when the command line "
        f"names it (--model {path}), never from a scenario or a recording alone",
    )


def shipped(model: Model) -> tuple[str, str] | None:
    """(path, text) of the model file that ``model`` came from, for a worker's
    ``install``; None for a bundled model."""
    for f in LOADED.values():
        if f.model is model:
            return f.path, f.source
    return None


def refuse_in_upload(scenario, name: str, error: type[Exception]) -> None:
    """``error`` (one line) if ``scenario`` names a model file: what a browser sends
    never runs, or reaches, a model file's code (docs/models.md)."""
    path = getattr(getattr(scenario, "model", None), "path", None)
    if path is not None:
        raise error(
            f"{name}: its model is the model file {Path(path).name}; the dashboard takes no model file from an "
            "upload (`rollobs replay --model FILE.py` names it on the command line)"
        )


def blame(e: BaseException) -> str | None:
    """The one line for an exception raised in a loaded model file's code during a
    run (its path, the line, the error), or None when no model file's frame is in it."""
    frames = [f for f in traceback.extract_tb(e.__traceback__) if f.filename in LOADED]
    if not frames:
        return None
    last = frames[-1]
    return f"{last.filename}: raised during the run (line {last.lineno}): {type(e).__name__}: {first_line(e)}"
