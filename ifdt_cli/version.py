"""The package's version, in one place: pyproject.toml reads it from here (setuptools' dynamic
version), so that `ifdt -V` and every written file need no look-up of the installed metadata
(importlib.metadata costs about 0.05 s at start-up)."""

VERSION = "0.4.0"
