"""`make demo`: decompose a bundled sample log end to end and say what came out.

Runs `ifdt decompose sample_logs/dyad.mcap -o out/dyad.ifdt.parquet --plot` through the CLI,
then reads the result back and prints a short summary per contact.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from rich import box
from rich.console import Console
from rich.table import Table
from rich.text import Text
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ifdt_cli.cli import app  # noqa: E402
from ifdt_cli.results import read_results  # noqa: E402

LOG = ROOT / "sample_logs" / "dyad.mcap"
OUT = ROOT / "out" / "dyad.ifdt.parquet"


def main() -> int:
    OUT.parent.mkdir(exist_ok=True)
    args = ["decompose", str(LOG.relative_to(ROOT)), "-o", str(OUT.relative_to(ROOT)), "--plot", "--no-progress"]
    print("$ ifdt " + " ".join(args))
    run = CliRunner().invoke(app, args)
    print(run.output.rstrip())
    if run.exit_code != 0:
        return run.exit_code
    frame, meta = read_results(OUT)
    ok = frame[frame.status == "ok"]
    print(f"\nResult: {OUT.relative_to(ROOT)} ({len(frame)} rows = samples x contacts), figure "
          f"{OUT.with_suffix('.png').relative_to(ROOT)}")
    print(f"Certified globally optimal: {frame.groupby('sample').certified.first().mean():.1%} of samples")
    table = Table(title="Per contact, mean over decomposed samples", title_justify="left",
                  box=box.SIMPLE_HEAD)
    for column in ("pad", "|f| [N]", "|f_m| [N]", "|f_c| [N]", "share of |f|^2 that only squeezes"):
        table.add_column(Text(column), justify="right")
    for pad, rows in ok.groupby("contact"):
        f = np.linalg.norm(rows[["f_x", "f_y", "f_z"]].to_numpy(), axis=1)
        fm = np.linalg.norm(rows[["fm_x", "fm_y", "fm_z"]].to_numpy(), axis=1)
        fc = np.linalg.norm(rows[["fc_x", "fc_y", "fc_z"]].to_numpy(), axis=1)
        table.add_row(str(pad), f"{f.mean():.2f}", f"{fm.mean():.2f}", f"{fc.mean():.2f}",
                      f"{np.sum(fc**2) / np.sum(f**2):.0%}")
    Console(highlight=False).print(table)
    print("\nNext: ifdt compare sample_logs/tripod_fast.mcap   (vl, yn and ifdt side by side)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
