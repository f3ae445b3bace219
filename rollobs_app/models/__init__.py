"""The models of the paper's class that rollobs runs, by name (``[model] name`` in a
scenario): each is a package here that builds one ``base.Model``. A model from a
Python file of the user's is ``files``' (docs/models.md), never registered here."""

from __future__ import annotations

import difflib

from ..errors import InvalidField
from .base import Model
from .lugre import MODEL as LUGRE
from .scalar import MODEL as SCALAR
from .vehicle import MODEL as SINGLE_TRACK

MODELS: dict[str, Model] = {m.name: m for m in (SINGLE_TRACK, SCALAR, LUGRE)}
DEFAULT = SINGLE_TRACK.name


def model(name: str) -> Model:
    """The model called ``name``; ``InvalidField`` on ``name`` names the closest."""
    if name in MODELS:
        return MODELS[name]
    close = difflib.get_close_matches(name, MODELS, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    raise InvalidField(
        "name",
        f"unknown model {name!r}: {hint}the models are {', '.join(MODELS)} "
        "(a model file's: [model] path, and --model FILE.py on the command line)",
    )


__all__ = ["DEFAULT", "MODELS", "Model", "model"]
