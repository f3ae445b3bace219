"""The bundled scenarios (``scenarios/*.toml``), by name."""

from __future__ import annotations

import difflib
from pathlib import Path

from ..errors import ScenarioError
from .toml import load

_PACKAGE = Path(__file__).resolve().parent.parent
# an installed wheel carries them inside the package; a checkout has them at the top
SCENARIO_DIR = _PACKAGE / "scenarios" if (_PACKAGE / "scenarios").is_dir() else _PACKAGE.parent / "scenarios"


def bundled(model: str | None = None) -> dict[str, Path]:
    """The bundled scenarios by name (of the model called ``model`` only, if given)."""
    named = {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.toml"))}
    return named if model is None else {n: p for n, p in named.items() if load(p).model.name == model}


def resolve(name_or_path: str) -> Path:
    """A bundled scenario's name, or a path to a TOML file. What is neither (no such
    file, and no folder or suffix that makes it a path) is a ``ScenarioError`` line
    with the closest bundled name; a missing path is left to ``load`` to say so."""
    named = bundled()
    if name_or_path in named:
        return named[name_or_path]
    path = Path(name_or_path)
    if path.exists() or path.suffix or len(path.parts) != 1:
        return path
    close = difflib.get_close_matches(name_or_path, named, n=1)
    hint = f"; did you mean {close[0]}?" if close else ""
    raise ScenarioError(
        f"{name_or_path}: no bundled scenario and no file of that name{hint} (`rollobs scenarios` lists them)"
    )


def describe(path: Path) -> str:
    """The one-line description (``meta.description``)."""
    try:
        return load(path).meta.description
    except ScenarioError as e:
        return f"(invalid: {e})"
