"""The longitudinal LuGre quarter car (``model``): one wheel's contact patch with
distributed LuGre friction, every term of the paper's class at work (K1, K2, K3, h1)."""

from .model import MODEL

__all__ = ["MODEL"]
