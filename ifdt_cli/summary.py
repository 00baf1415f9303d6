"""Per-trial statistics of decomposition results and their report: `ifdt summary`
(docs/design.md, section 8.1).

:func:`trial_statistics` takes a results table (docs/design.md, section 7; pandas and numpy, no
solver) and gives one row per (method, contact) and, where the layout names partners, per
(method, partner); :func:`statistics_of_files` does so for results files, :func:`summary_document`
gives the table as text, CSV or JSON and :func:`write_table` writes it as a file (.csv, .json or
.parquet, atomically). Forces in N, object frame. Per method, over its samples with status ``ok``
unless said otherwise:

- ``samples``: the method's samples in the file; ``ok``: how many it decomposed.
- ``certified``: ifdt only, the share of the ``ok`` samples whose result is certified globally
  optimal; null for the other methods.
- ``fm_mean``, ``fm_p95``, ``fc_mean``, ``fc_p95``: mean and 95th percentile (linear
  interpolation between order statistics) of |f_m| and |f_c| [N].
- ``fm_share``: its sum over the samples of |f_m| divided by the same sum over every member of
  its level (all contacts, or all partners), so the shares of a level add up to 1.
- ``leads``: the share of samples in which its |f_m| is the largest of its level (on an exact
  tie the first in layout order).
- ``switches``: ifdt only, and only where the file has a boolean ``switch`` column: the number of
  samples flagged (the optimum changed basin); null otherwise.
- ``taum_mean``, ``tauc_mean``: mean |tau_m| and |tau_c| [N m] of a contact, where the layout's
  contacts transmit torques (some torque in the file is not 0); null otherwise and on partner rows.

A **partner's** force is the vector sum of its pads' forces per sample, and its |f_m| and |f_c|
are the magnitudes of those sums: what the partner as a whole applies to the object (a squeeze
between its own pads cancels out). Pads that belong to no partner take no part in the partner
rows. The columns and their types are the same for every file (:data:`COLUMNS`), so tables of
several trials concatenate into one.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from rich import box
from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from .version import VERSION
from .atomic import check_folder, probe_writable, replaced_atomically
from .errors import InputError, OutputError
from .layout import parse_layout
from .tables import Document, render

#: the summary table's columns and their pandas types, in order (the same for every trial)
COLUMNS: dict[str, str] = {
    "results": "string",      # the results file it was computed from
    "log": "string",          # the log that file was computed from
    "level": "string",        # "contact" or "partner"
    "method": "string",
    "contact": "Int64",       # pad id (contact rows), null on partner rows
    "partner": "string",      # partner name (partner rows), null on contact rows
    "pads": "string",         # the pad ids of the row, e.g. "1" or "1,2"
    "samples": "Int64",
    "ok": "Int64",
    "certified": "Float64",   # share of the ok samples [1]
    "fm_mean": "Float64",     # [N]
    "fm_p95": "Float64",      # [N]
    "fc_mean": "Float64",     # [N]
    "fc_p95": "Float64",      # [N]
    "fm_share": "Float64",    # [1]
    "leads": "Float64",       # [1]
    "switches": "Int64",
    "taum_mean": "Float64",   # [N m]
    "tauc_mean": "Float64",   # [N m]
    "unit": "string",         # the unit of the force columns
}
#: the unit of every force statistic
FORCE_UNIT = "N"
FM = ["fm_x", "fm_y", "fm_z"]
FC = ["fc_x", "fc_y", "fc_z"]
TAUM = ["taum_x", "taum_y", "taum_z"]
TAUC = ["tauc_x", "tauc_y", "tauc_z"]
#: result columns a summary needs
NEEDED = ["sample", "method", "contact", "status", *FM, *FC]


def partners_from_layout(text: str | None, source: str) -> dict[str, tuple[int, ...]]:
    """The ``partners:`` mapping (partner name -> pad ids) of a layout's YAML text; {} without one.

    The text is parsed and checked as every layout is (layout.parse_layout); source names the
    file in errors (exit 2)."""
    if not text:
        return {}
    return parse_layout(text, source=source).partners


def trial_statistics(frame: pd.DataFrame, partners: Mapping[str, tuple[int, ...]] | None = None, *,
              results: str = "", log: str = "") -> pd.DataFrame:
    """The summary rows of one results table (module docstring), with the types of COLUMNS.

    frame: the tidy results of one file (any methods); partners: partner name -> pad ids;
    results, log: the names the rows carry. Raises InputError (naming ``results``) when a column
    is missing or a partner names a pad the table does not have."""
    missing = [c for c in NEEDED if c not in frame]
    if missing:
        raise InputError(f"not an ifdt results table (no column {missing[0]})", source=results,
                         fix="give .parquet files written by `ifdt decompose` or `ifdt compare`.")
    partners = dict(partners or {})
    contacts = pd.unique(frame["contact"]).tolist()
    for name, pads in partners.items():
        unknown = [p for p in pads if p not in contacts]
        if unknown:
            raise InputError(f"the layout's partner '{name}' names pad {unknown[0]}, which the results "
                             f"do not have (pads {', '.join(map(str, contacts))})", source=results,
                             fix="correct 'partners' in the layout and decompose the log again.")
    rows = []
    torques = all(c in frame for c in TAUM + TAUC) and bool(np.any(frame[TAUM + TAUC].fillna(0.0).to_numpy() != 0))
    for method in pd.unique(frame["method"]):
        rows += _method_rows(frame[frame["method"] == method], str(method), contacts, partners, torques)
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    table["results"], table["log"], table["unit"] = results, log, FORCE_UNIT
    return conform(table)


def conform(table: pd.DataFrame) -> pd.DataFrame:
    """The table with exactly the columns of COLUMNS, in order, with their types."""
    return pd.DataFrame({name: pd.Series(table[name], dtype=kind) if name in table
                         else pd.Series(pd.NA, index=table.index, dtype=kind)
                         for name, kind in COLUMNS.items()}).reset_index(drop=True)


def combine(tables: list[pd.DataFrame]) -> pd.DataFrame:
    """Several trials' summaries as one table (an empty table with the same columns for none)."""
    return conform(pd.concat(tables, ignore_index=True)) if tables else conform(pd.DataFrame(columns=list(COLUMNS)))


def _method_rows(rows: pd.DataFrame, method: str, contacts: list[int],
                 partners: dict[str, tuple[int, ...]], torques: bool = False) -> list[dict]:
    """The contact rows, then the partner rows, of one method's part of a results table."""
    per_sample = rows.drop_duplicates("sample")      # per-sample columns repeat on every contact
    ok = rows[rows["status"] == "ok"]
    n_ok = int(ok["sample"].nunique())
    common = {"method": method, "samples": int(per_sample.shape[0]), "ok": n_ok,
              "certified": _certified_share(per_sample, method), "switches": _switches(per_sample, method)}
    levels = [("contact", {c: (c,) for c in contacts}, _contact_magnitudes(ok))]
    if partners:
        levels.append(("partner", partners, _partner_magnitudes(ok, partners)))
    out = []
    twists = _torque_means(ok) if torques else {}
    for level, members, magnitudes in levels:
        for member, values in _level_stats(magnitudes, list(members), n_ok).items():
            out.append({**common, **values, "level": level, "pads": ",".join(map(str, members[member])),
                        "contact": member if level == "contact" else None,
                        "partner": member if level == "partner" else None,
                        **(twists.get(member, {}) if level == "contact" else {})})
    return out


def _torque_means(ok: pd.DataFrame) -> dict:
    """Per contact of the ok rows: taum_mean and tauc_mean [N m]."""
    magnitudes = pd.DataFrame({"member": ok["contact"].to_numpy(), "taum_mean": _norm(ok[TAUM]),
                               "tauc_mean": _norm(ok[TAUC])})
    return magnitudes.groupby("member", sort=False).mean().to_dict("index")


def _certified_share(per_sample: pd.DataFrame, method: str) -> float | None:
    if method != "ifdt" or "certified" not in per_sample:
        return None
    ok = per_sample[per_sample["status"] == "ok"]
    return float(ok["certified"].fillna(False).astype(bool).mean()) if len(ok) else None


def _switches(per_sample: pd.DataFrame, method: str) -> int | None:
    if method != "ifdt" or "switch" not in per_sample:
        return None
    return int(per_sample["switch"].fillna(False).astype(bool).sum())


def _norm(vectors: pd.DataFrame) -> np.ndarray:
    return np.sqrt(np.sum(vectors.to_numpy(dtype=float) ** 2, axis=1))


def _contact_magnitudes(ok: pd.DataFrame) -> pd.DataFrame:
    """|f_m| and |f_c| [N] per (sample, contact) of the ok rows, as (sample, member, fm, fc)."""
    return pd.DataFrame({"sample": ok["sample"].to_numpy(), "member": ok["contact"].to_numpy(),
                         "fm": _norm(ok[FM]), "fc": _norm(ok[FC])})


def _partner_magnitudes(ok: pd.DataFrame, partners: dict[str, tuple[int, ...]]) -> pd.DataFrame:
    """|sum of the pads' f_m| and |sum of the pads' f_c| [N] per (sample, partner)."""
    parts = []
    for name, pads in partners.items():
        sums = ok[ok["contact"].isin(pads)].groupby("sample", sort=True)[FM + FC].sum()
        parts.append(pd.DataFrame({"sample": sums.index.to_numpy(), "member": name,
                                   "fm": _norm(sums[FM]), "fc": _norm(sums[FC])}))
    # partner by partner in layout order: within a sample the first partner has the lower row
    # label, which is what breaks an exact tie in "leads" (idxmax takes the first)
    return pd.concat(parts, ignore_index=True)


def _level_stats(magnitudes: pd.DataFrame, members: list, n_ok: int) -> dict:
    """Per member of one level: fm_mean, fm_p95, fc_mean, fc_p95 [N], fm_share, leads."""
    grouped = magnitudes.groupby("member", sort=False)
    mean, p95 = grouped[["fm", "fc"]].mean(), grouped[["fm", "fc"]].quantile(0.95)
    fm_total = grouped["fm"].sum()
    total = float(fm_total.sum())
    leaders = magnitudes.loc[magnitudes.groupby("sample", sort=False)["fm"].idxmax(), "member"]
    lead_count = leaders.value_counts()
    stats = {}
    for member in members:
        present = member in mean.index
        stats[member] = {
            "fm_mean": mean.at[member, "fm"] if present else None,
            "fm_p95": p95.at[member, "fm"] if present else None,
            "fc_mean": mean.at[member, "fc"] if present else None,
            "fc_p95": p95.at[member, "fc"] if present else None,
            "fm_share": float(fm_total[member]) / total if present and total > 0 else None,
            "leads": float(lead_count.get(member, 0)) / n_ok if n_ok else None,
        }
    return stats


#: file metadata that marks a summary table, so that a folder of results can hold one
TABLE_KEY, TABLE_KIND = b"ifdt.table", b"summary"
#: the output formats -o chooses by suffix
SUFFIXES = (".csv", ".json", ".parquet")
UNIT_NOTE = "\n".join((
    f"|f_m|, |f_c| [{FORCE_UNIT}], object frame; a partner's force: the sum of its pads' forces.",
    "ok: share decomposed; cert: share of those certified (ifdt); sw: switches (ifdt)",
    "share: of its level's total |f_m|; leads: share of samples with the top |f_m|"))
ARROW_TYPES = {"string": pa.string(), "Int64": pa.int64(), "Float64": pa.float64()}
UNITS = {"fm_mean": FORCE_UNIT, "fm_p95": FORCE_UNIT, "fc_mean": FORCE_UNIT, "fc_p95": FORCE_UNIT,
         "certified": "1", "fm_share": "1", "leads": "1", "taum_mean": "N m", "tauc_mean": "N m"}
#: the note under a table that shows torques
TORQUE_NOTE = "|tau_m|, |tau_c| [N m]: about each contact point, object frame."


def results_files(items: list[str | Path]) -> list[Path]:
    """Files as given, folders as the .parquet results they hold (sorted; summary tables that
    `ifdt summary -o` wrote there are left out)."""
    files: list[Path] = []
    for item in items:
        path = Path(item)
        if not path.is_dir():
            files.append(path)
            continue
        found = [p for p in sorted(path.glob("*.parquet")) if p.is_file() and not _is_summary(p)]
        if not found:
            raise InputError("the folder holds no .parquet results", source=str(path),
                             fix="give a folder of `ifdt decompose` or `ifdt compare` results, or the files.")
        files.extend(found)
    return files


def _is_summary(path: Path) -> bool:
    try:
        meta = pq.read_schema(path).metadata or {}
    except (pa.ArrowInvalid, OSError):
        return False                # not Parquet at all: reading it reports that
    return meta.get(TABLE_KEY) == TABLE_KIND


def statistics_of_files(paths: list[Path]) -> pd.DataFrame:
    """One summary table of every results file, in order."""
    from .results import read_results

    tables = []
    for path in paths:
        frame, meta = read_results(path)
        try:
            log = json.loads(meta.get("ifdt.source", "{}")).get("name") or path.name
        except (json.JSONDecodeError, AttributeError):
            log = path.name
        partners = partners_from_layout(meta.get("ifdt.layout"), source=str(path))
        tables.append(trial_statistics(frame, partners, results=str(path), log=str(log)))
    return combine(tables)


def check_table_output(output: Path, inputs: list[Path]) -> str:
    """The format (csv, json, parquet) that -o names by its suffix; fails before any work if the
    file would replace an input or cannot be chosen."""
    suffix = output.suffix.lower()
    if output.is_dir() or suffix not in SUFFIXES:
        raise OutputError("-o must name a .csv, .json or .parquet file", source=str(output),
                          fix="give e.g. -o summary.csv.")
    check_folder(output)
    if any(output.resolve() == p.resolve() for p in inputs):
        raise OutputError("-o would replace one of the results being summarised", source=str(output),
                          fix="choose another file name.")
    probe_writable(output, what="summary table")
    return suffix[1:]


def write_table(table: pd.DataFrame, output: Path, kind: str) -> Path:
    """Write the table as csv, json or parquet (with the units in the field metadata)."""
    with replaced_atomically(output, "summary table") as temp:
        if kind == "parquet":
            pq.write_table(arrow_table(table), temp)
        else:
            Path(temp).write_text(render(summary_document(table), kind) + "\n")
    return output


def arrow_table(table: pd.DataFrame) -> pa.Table:
    """The table with the one Arrow type per column of COLUMNS (no null-typed column, whatever
    the rows) and a unit per force and share column."""
    fields = [pa.field(name, ARROW_TYPES[kind], metadata={"unit": UNITS[name]} if name in UNITS else None)
              for name, kind in COLUMNS.items()]
    arrow = pa.Table.from_pandas(table, schema=pa.schema(fields), preserve_index=False)
    return arrow.replace_schema_metadata({TABLE_KEY: TABLE_KIND, b"ifdt.version": VERSION.encode()})


def summary_document(table: pd.DataFrame) -> Document:
    """The table in every form: as text one rich table per results file, as CSV its rows (null as
    an empty field), as JSON a list with one object per row (null for null)."""
    records = [{k: None if pd.isna(v) else v for k, v in row.items()} for row in table.to_dict("records")]
    return Document(text=summary_text(table), header=list(table.columns),
                    rows=[list(row.values()) for row in records], data=records)


def summary_text(table: pd.DataFrame) -> RenderableType:
    """One rich table per results file, titled by its log and file; fits 80 columns."""
    parts: list[RenderableType] = []
    for results, rows in table.groupby("results", sort=False):
        samples = ", ".join(f"{m} {n}" for m, n in rows.groupby("method", sort=False)["samples"].first().items())
        title = f"{rows['log'].iloc[0]} ({Path(str(results)).name}): samples {samples}"
        grid = Table(title=Text(title), title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False,
                     collapse_padding=True)
        for name in ("method", "pad/partner", "ok", "cert", "|f_m|\nmean", "|f_m|\np95", "|f_c|\nmean",
                     "|f_c|\np95", "share", "leads", "sw"):
            grid.add_column(Text(name), justify="left" if name in ("method", "pad/partner") else "right",
                            overflow="fold")
        previous = None
        for row in rows.itertuples(index=False):
            who = f"pad {row.contact}" if row.level == "contact" else f"{row.partner} ({row.pads})"
            grid.add_row(*map(Text, (
                "" if row.method == previous else str(row.method), who,
                _percent(row.ok / row.samples if row.samples else None), _percent(row.certified),
                *(_force(getattr(row, c)) for c in ("fm_mean", "fm_p95", "fc_mean", "fc_p95")),
                _percent(row.fm_share), _percent(row.leads),
                "-" if pd.isna(row.switches) else str(row.switches))))
            previous = row.method
        parts.append(grid)
        if rows["tauc_mean"].notna().any():
            parts.append(_torque_grid(rows))
    parts.append(Text(UNIT_NOTE))
    if table["tauc_mean"].notna().any():
        parts.append(Text(TORQUE_NOTE))
    return Group(*parts)


def _torque_grid(rows: pd.DataFrame) -> Table:
    """The mean torques per contact of one results file, where its contacts transmit torques."""
    grid = Table(box=box.SIMPLE_HEAD, pad_edge=False, collapse_padding=True)
    for name in ("method", "pad", "|tau_m| mean", "|tau_c| mean"):
        grid.add_column(Text(name), justify="left" if name in ("method", "pad") else "right")
    previous = None
    for row in rows[rows["level"] == "contact"].itertuples(index=False):
        grid.add_row(*map(Text, ("" if row.method == previous else str(row.method), f"pad {row.contact}",
                                 _force(row.taum_mean), _force(row.tauc_mean))))
        previous = row.method
    return grid


def _force(value) -> str:
    return "-" if pd.isna(value) else f"{value:.2f}"


def _percent(value) -> str:
    return "-" if value is None or pd.isna(value) else f"{value:.0%}"
