"""A minimal model of the class: one lumped state, one contact patch, one input
(``model``). It proves the seam: everything generic runs it as it runs the vehicle."""

from .model import MODEL

__all__ = ["MODEL"]
