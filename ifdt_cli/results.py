"""The tidy results table and its Parquet file (docs/design.md, section 7).

One row per (sample, method, contact). Forces in newtons and positions in metres, object frame;
z columns are 0 for a planar (dims: 2) layout.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from . import __version__
from .atomic import probe_writable, replaced_atomically
from .errors import OutputError
from .methods.base import Decomposition

AXES = ("x", "y", "z")
BASE_COLUMNS = (
    ["sample", "t", "t_ns", "method", "contact"]
    + [f"r_{a}" for a in AXES] + [f"f_{a}" for a in AXES]
    + [f"fc_{a}" for a in AXES] + [f"fm_{a}" for a in AXES]
    + ["status", "objective", "bound_violation", "iterations", "solve_us"]
)


def _pad3(values: np.ndarray) -> np.ndarray:
    """(..., d) -> (..., 3) with zeros for the missing z of a planar problem."""
    if values.shape[-1] == 3:
        return values
    return np.concatenate([values, np.zeros(values.shape[:-1] + (3 - values.shape[-1],))], axis=-1)


def to_frame(decomposition: Decomposition, t_ns: np.ndarray, pad_ids: list[int],
             contact_positions: np.ndarray) -> pd.DataFrame:
    """The tidy table of one method's decomposition of S samples (S * N rows, sample-major)."""
    s, n, _ = decomposition.forces.shape
    t_ns = np.asarray(t_ns, dtype=np.int64)
    columns: dict[str, np.ndarray] = {
        "sample": np.repeat(np.arange(s, dtype=np.int64), n),
        "t": np.repeat((t_ns - t_ns[0]) / 1e9 if s else np.zeros(0), n),
        "t_ns": np.repeat(t_ns, n),
        "method": np.full(s * n, decomposition.method, dtype=object),
        "contact": np.tile(np.asarray(pad_ids, dtype=np.int64), s),
    }
    positions = np.broadcast_to(_pad3(np.asarray(contact_positions, float)), (s, n, 3))
    for prefix, values in (("r", positions), ("f", _pad3(decomposition.forces)),
                           ("fc", _pad3(decomposition.compensating)), ("fm", _pad3(decomposition.manipulating))):
        flat = values.reshape(s * n, 3)
        for k, axis in enumerate(AXES):
            columns[f"{prefix}_{axis}"] = flat[:, k].astype(float)
    for name in ("status", "objective", "bound_violation", "iterations", "solve_us"):
        columns[name] = np.repeat(getattr(decomposition, name), n)
    for name, values in decomposition.diagnostics.items():
        columns[name] = np.repeat(values, n)
    frame = pd.DataFrame(columns)
    frame["status"] = frame["status"].astype(str)
    frame["iterations"] = frame["iterations"].astype(np.int64)
    if "certified" in frame:
        frame["certified"] = frame["certified"].astype(bool)
    return frame


def file_digest(path: Path) -> str:
    """sha256 of a file, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class Provenance:
    """What the file metadata records: the layout YAML, settings, the input file and damage."""

    layout_yaml: str
    settings: dict
    source: Path
    damage: str | None = None

    def metadata(self) -> dict[bytes, bytes]:
        source = {"name": self.source.name, "sha256": file_digest(self.source)} if self.source.exists() else {"name": str(self.source)}
        meta = {
            "ifdt.layout": self.layout_yaml,
            "ifdt.settings": json.dumps(self.settings, sort_keys=True, default=str),
            "ifdt.version": __version__,
            "ifdt.source": json.dumps(source),
        }
        if self.damage:
            meta["ifdt.damage"] = self.damage
        return {k.encode(): v.encode() for k, v in meta.items()}


def check_output(path: str | Path) -> Path:
    """Fail now, before any work is done, if a result cannot be written at path.

    Tries what write_results will do: create a temporary file beside the target (and removes it).
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{folder} is a file, not a folder", source=str(path),
                          fix="choose an output path inside a folder with -o.")
    if not folder.is_dir():
        raise OutputError("the output folder does not exist", source=str(path),
                          fix=f"create {folder} first or choose another -o.")
    if path.is_dir():
        raise OutputError("is a folder, not a file", source=str(path),
                          fix="give a file name ending in .parquet, or a folder for several logs.")
    probe_writable(path)
    return path


def write_results(path: str | Path, frame: pd.DataFrame, provenance: Provenance) -> Path:
    """Write the table to Parquet atomically: a temporary file beside the target, then a rename.

    An error or an interruption (Ctrl-C) on the way removes the temporary file; the target is
    either the complete new file or untouched.
    """
    path = check_output(path)
    table = pa.Table.from_pandas(frame, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **provenance.metadata()})
    with replaced_atomically(path, "result") as temp:
        pq.write_table(table, temp)
    return path


def read_results(path: str | Path) -> tuple[pd.DataFrame, dict[str, str]]:
    """A results file's table and its ifdt.* metadata."""
    path = Path(path)
    if not path.exists():
        raise OutputError("no such results file", source=str(path),
                          fix="give a .parquet file written by `ifdt decompose` or `ifdt compare`.")
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as err:
        raise OutputError("not a Parquet results file", source=str(path),
                          fix="give a .parquet file written by `ifdt decompose` or `ifdt compare`.") from err
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items() if k.startswith(b"ifdt.")}
    frame = table.to_pandas()
    missing = [c for c in BASE_COLUMNS if c not in frame]
    if missing:
        raise OutputError(f"not an ifdt results table (no column {missing[0]})", source=str(path),
                          fix="give a .parquet file written by `ifdt decompose` or `ifdt compare`.")
    return frame, meta
