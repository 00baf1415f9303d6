"""Several methods on the same samples: the summary table of `ifdt compare`.

One row per method: how many samples it decomposed, how often it produced virtual forces
(bound_violation > 1e-9 relative to the sample's largest |f_i|^2: a manipulating plus compensating
force that does more work than the measured force, eq. 6), the mean |f_c| and |f_m| per contact
[N] over the samples it decomposed, and its time per sample [us].
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import asdict, dataclass

import numpy as np

from .methods import Decomposition

#: a bound violation larger than this fraction of the largest |f_i|^2 counts as a virtual force
VIRTUAL_RTOL = 1e-9


@dataclass(frozen=True)
class MethodSummary:
    """One method's row of the comparison table."""

    method: str
    samples: int
    decomposed: float            # share of samples with status ok
    empty: float                 # share with status empty
    virtual: float               # share of decomposed samples with virtual forces
    mean_cf: dict[int, float]    # per pad id [N]
    mean_mf: dict[int, float]    # per pad id [N]
    us_per_sample: float


def summarise(decomposition: Decomposition, pad_ids: list[int]) -> MethodSummary:
    """The comparison row of one method's decomposition."""
    d = decomposition
    ok = d.status == "ok"
    n_ok = int(ok.sum())
    peak = np.max(np.sum(d.forces**2, axis=2), axis=1)
    virtual = ok & (d.bound_violation > VIRTUAL_RTOL * np.maximum(peak, 1e-300))
    cf = np.linalg.norm(d.compensating[ok], axis=2)
    mf = np.linalg.norm(d.manipulating[ok], axis=2)
    samples = d.n_samples
    tried = d.status != "missing"          # missing samples cost no method time
    return MethodSummary(
        method=d.method, samples=samples,
        decomposed=n_ok / samples if samples else 0.0,
        empty=float(np.mean(d.status == "empty")) if samples else 0.0,
        virtual=float(virtual.sum()) / n_ok if n_ok else 0.0,
        mean_cf={pid: float(cf[:, k].mean()) if n_ok else float("nan") for k, pid in enumerate(pad_ids)},
        mean_mf={pid: float(mf[:, k].mean()) if n_ok else float("nan") for k, pid in enumerate(pad_ids)},
        us_per_sample=float(np.mean(d.solve_us[tried])) if np.any(tried) else 0.0)


def table_rows(summaries: list[MethodSummary]) -> tuple[list[str], list[list[str]]]:
    """Header and text cells of the comparison table."""
    pads = list(summaries[0].mean_cf) if summaries else []
    header = (["method", "samples", "decomposed", "empty", "virtual"]
              + [f"|fc{p}| N" for p in pads] + [f"|fm{p}| N" for p in pads] + ["us/sample"])
    rows = []
    for s in summaries:
        rows.append([s.method, str(s.samples), f"{s.decomposed:.1%}", f"{s.empty:.1%}", f"{s.virtual:.1%}"]
                    + [_number(s.mean_cf[p]) for p in pads] + [_number(s.mean_mf[p]) for p in pads]
                    + [f"{s.us_per_sample:.1f}"])
    return header, rows


def _number(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.3f}"


def render_text(summaries: list[MethodSummary]) -> str:
    """Plain aligned columns, for pipes and files."""
    header, rows = table_rows(summaries)
    widths = [max(len(r[k]) for r in [header, *rows]) for k in range(len(header))]
    lines = ["  ".join(cell.rjust(w) if k else cell.ljust(w) for k, (cell, w) in enumerate(zip(r, widths)))
             for r in [header, *rows]]
    return "\n".join(lines)


def render_csv(summaries: list[MethodSummary]) -> str:
    """One CSV row per method, numbers unformatted."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    pads = list(summaries[0].mean_cf) if summaries else []
    writer.writerow(["method", "samples", "decomposed", "empty", "virtual"]
                    + [f"mean_fc_{p}" for p in pads] + [f"mean_fm_{p}" for p in pads] + ["us_per_sample"])
    for s in summaries:
        writer.writerow([s.method, s.samples, s.decomposed, s.empty, s.virtual]
                        + [s.mean_cf[p] for p in pads] + [s.mean_mf[p] for p in pads] + [s.us_per_sample])
    return out.getvalue().rstrip("\n")


def render_json(summaries: list[MethodSummary]) -> str:
    """A JSON list of the rows (NaN as null)."""
    def clean(value):
        if isinstance(value, float) and not np.isfinite(value):
            return None
        if isinstance(value, dict):
            return {str(k): clean(v) for k, v in value.items()}
        return value
    return json.dumps([{k: clean(v) for k, v in asdict(s).items()} for s in summaries], indent=2)


def render_rich(summaries: list[MethodSummary]):
    """A rich Table for a terminal."""
    from rich.table import Table

    header, rows = table_rows(summaries)
    table = Table(title="ifdt compare", show_lines=False)
    for k, name in enumerate(header):
        table.add_column(name, justify="left" if k == 0 else "right")
    for row in rows:
        table.add_row(*row)
    return table


RENDERERS = {"text": render_text, "csv": render_csv, "json": render_json}
