"""Decomposition methods behind one interface, kept in a registry by name."""

from .base import METHODS, Decomposition, Method, MethodOutput, decompose, get_method, register


def _load_all() -> None:
    """Import the built-in methods so that they register themselves."""
    from . import ifdt, two_finger, vl, yn  # noqa: F401


_load_all()

__all__ = ["METHODS", "Decomposition", "Method", "MethodOutput", "decompose", "get_method", "register"]
