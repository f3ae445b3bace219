"""The paper's example (Section 4): the single-track vehicle with distributed Dahl
friction (``model``), and the column schema of its outputs (``columns``)."""

from .model import MODEL

__all__ = ["MODEL"]
