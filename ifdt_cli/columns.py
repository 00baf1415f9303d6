"""The columns of the results table, each declared once: name, Arrow type, unit and meaning.

The table's own columns are :data:`TABLE_COLUMNS` (per-contact vectors declared as
:class:`Vector`, three columns each); every method declares the per-sample columns it adds in
``Method.columns``. :mod:`ifdt_cli.results` builds the Parquet schema from these declarations,
and docs/design.md's table (section 7) is checked against them by the tests. Pure data: no
pyarrow here, so that a method can declare its columns without loading it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

AXES = ("x", "y", "z")
#: the types a column may have (Arrow type names); strings are stored dictionary-encoded
KINDS = ("int64", "float64", "bool", "string")
# what Column.missing and Column.dtype give per kind (looked up for every column of every call)
_MISSING = {"float64": np.nan, "bool": False, "int64": 0}
_DTYPES = {"float64": np.float64, "bool": np.bool_, "int64": np.int64}


@dataclass(frozen=True)
class Column:
    """One column of the results table.

    kind: one of :data:`KINDS`; unit: e.g. "N", "N^2", "s", or None for a count, a ratio, a flag
    or a name; meaning: one line, as docs/design.md's table gives it.
    """

    name: str
    kind: str
    unit: str | None
    meaning: str

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"column {self.name}: kind {self.kind!r} is not one of {', '.join(KINDS)}")

    @property
    def missing(self) -> Any:
        """What the column holds for a sample the method did not decompose (written as null for
        float and string columns; False and 0 for flags and counts)."""
        return _MISSING.get(self.kind)

    @property
    def dtype(self) -> type:
        """The numpy dtype of the column's values in memory."""
        return _DTYPES.get(self.kind, object)


@dataclass(frozen=True)
class Vector:
    """A per-contact vector quantity: three float64 columns ``<prefix>_x``, ``_y``, ``_z`` in
    the object frame, z = 0 on a planar layout.

    field: the :class:`~ifdt_cli.model.Decomposition` attribute that holds it, (S, N, d), or
    ``contact_positions`` for the layout's (N, d) positions.
    """

    prefix: str
    unit: str
    meaning: str
    field: str

    @property
    def columns(self) -> tuple[Column, ...]:
        return tuple(Column(f"{self.prefix}_{a}", "float64", self.unit, self.meaning) for a in AXES)


#: the per-contact torques of contacts that transmit them (docs/design.md, section 10); zero
#: where the method gives none (point contacts); files written before torques lack them
TORQUE_VECTORS = (
    Vector("tau", "N m", "measured torque about the contact point, object frame (section 10; 0 at point contacts)",
           "torques"),
    Vector("tauc", "N m", "compensating torque", "compensating_torques"),
    Vector("taum", "N m", "manipulating torque", "manipulating_torques"),
)
#: the per-contact vectors of every row, in column order
VECTORS = (
    Vector("r", "m", "contact position, object frame", "contact_positions"),
    Vector("f", "N", "measured force, object frame", "forces"),
    Vector("fc", "N", "compensating force", "compensating"),
    Vector("fm", "N", "manipulating force", "manipulating"),
    *TORQUE_VECTORS,
)

#: the columns every results file has, in order, before the methods' own (:data:`VECTORS`
#: between ``contact`` and ``status``)
KEY_COLUMNS = (
    Column("sample", "int64", None, "index of the sample, from 0"),
    Column("t", "float64", "s", "time since the first sample"),
    Column("t_ns", "int64", "ns", "the sample's time on the log's own clock"),
    Column("method", "string", None, "`ifdt`, `vl`, `yn` or `two-finger`"),
    Column("contact", "int64", None, "the pad id"),
)
#: per-sample values of every method (Decomposition attributes of the same names)
SAMPLE_COLUMNS = (
    Column("status", "string", None, "`ok`, `empty`, `failed` or `missing` (section 5)"),
    Column("objective", "float64", "N^2", "sum over contacts of |f_c,i|^2"),
    Column("bound_violation", "float64", "N^2", "max over contacts of |f_c,i|^2 + |f_m,i|^2 - |f_i|^2"),
    Column("iterations", "int64", None, "solver iterations for the sample"),
    Column("solve_us", "float64", "us", "time the method spent on the sample"),
)
TABLE_COLUMNS = (*KEY_COLUMNS, *(c for v in VECTORS for c in v.columns), *SAMPLE_COLUMNS)
