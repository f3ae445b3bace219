"""The bundled scenarios (``scenarios/*.toml``), by name."""

from __future__ import annotations

from pathlib import Path

from ..errors import ScenarioError
from .toml import load

_PACKAGE = Path(__file__).resolve().parent.parent
# an installed wheel carries them inside the package; a checkout has them at the top
SCENARIO_DIR = _PACKAGE / "scenarios" if (_PACKAGE / "scenarios").is_dir() else _PACKAGE.parent / "scenarios"


def bundled() -> dict[str, Path]:
    """The bundled scenarios by name."""
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.toml"))}


def resolve(name_or_path: str) -> Path:
    """A bundled scenario's name, or a path to a TOML file."""
    named = bundled()
    if name_or_path in named:
        return named[name_or_path]
    return Path(name_or_path)


def describe(path: Path) -> str:
    """The one-line description (``meta.description``)."""
    try:
        return load(path).meta.description
    except ScenarioError as e:
        return f"(invalid: {e})"
