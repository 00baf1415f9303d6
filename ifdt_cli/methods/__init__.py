"""Decomposition methods behind one interface, kept in a registry by name and imported on first use."""

from ..model import Decomposition
from .base import METHODS, Method, MethodOutput, decompose, get_method, register

__all__ = ["METHODS", "Decomposition", "Method", "MethodOutput", "decompose", "get_method", "register"]
