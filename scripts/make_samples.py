"""Regenerate the bundled sample logs and their README: ``python scripts/make_samples.py [DIR]``.

Every sample is a simulated trial (ifdt_cli.simulate) like the paper's experiments (section IV),
written with ifdt_cli.io. The output is deterministic: rerunning gives identical files.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from ifdt_cli.layout import load_layout
from ifdt_cli.simulate import simulate_trial
from ifdt_cli.io import write_log

ROOT = Path(__file__).resolve().parents[1]
COMMAND = ".venv/bin/python scripts/make_samples.py   (or: make samples)"


@dataclass(frozen=True)
class Sample:
    file: str
    layout: str
    what: str
    simulation: dict = field(default_factory=dict)
    writer: dict = field(default_factory=dict)


SAMPLES = (
    Sample("tripod_fast.mcap", "tripod-120",
           "Precision grasp, fast trial (paper Fig. 8a): three pads 120 deg apart, 10 kg, one "
           "circle per 1.5 s. MCAP, JSON messages {fx, fy, fz}, one topic per pad, own clocks.",
           dict(duration_s=4.5, rate_hz=200.0, mass_kg=10.0, period_s=1.5, seed=1),
           dict(encoding="json")),
    Sample("tripod_slow_ros2.mcap", "tripod-120",
           "Precision grasp, slow trial (paper Fig. 8b): 5 kg, one circle per 4 s. MCAP, ROS 2 "
           "CDR geometry_msgs/msg/WrenchStamped.",
           dict(duration_s=5.0, rate_hz=100.0, mass_kg=5.0, period_s=4.0, seed=2),
           dict(encoding="ros2")),
    Sample("dyad.mcap", "dyad-120-60-120-60",
           "Human-human collaboration (paper Fig. 9): four pads at 120-60-120-60 deg, partner one "
           "on pads 1-2, partner two on pads 3-4, 10 kg, about two circles; partner one leads "
           "the first circle, partner two the second. MCAP, JSON messages.",
           dict(duration_s=5.5, rate_hz=100.0, mass_kg=10.0, period_s=2.5, seed=3),
           dict(encoding="json")),
    Sample("dyad.csv", "dyad-120-60-120-60",
           "The motion and forces of dyad.mcap, recorded by one data-acquisition clock shared "
           "by all pads (so one dense row per sample), as a wide CSV: time column t in seconds, "
           "forces to 1e-6 N; with the sidecar dyad.layout.yaml.",
           dict(duration_s=5.5, rate_hz=100.0, mass_kg=10.0, period_s=2.5, seed=3,
                clock_jitter=False),
           dict(encoding="wide", time_column="t", decimals=6)),
    Sample("tripod_long.csv", "tripod-120",
           "Precision grasp, 5 kg, one circle per 2.5 s, as a long CSV (t_ns, pad, fx, fy, fz): "
           "each pad on its own clock; with the sidecar tripod_long.layout.yaml.",
           dict(duration_s=4.0, rate_hz=100.0, mass_kg=5.0, period_s=2.5, seed=4),
           dict(encoding="long", decimals=6)),
)


def make(folder: Path) -> list[Path]:
    """Write every sample and the README into ``folder``; returns the paths written."""
    written = []
    for sample in SAMPLES:
        layout = load_layout(sample.layout)
        trial = simulate_trial(layout, **sample.simulation)
        written.append(write_log(folder / sample.file, trial, layout, **sample.writer))
    readme = folder / "README.md"
    readme.write_text(readme_text())
    return written + [readme]


def _args(args: dict) -> str:
    return "".join(f", {k}={v!r}" for k, v in args.items())


def readme_text() -> str:
    lines = [
        "# Sample logs",
        "",
        "Simulated trials like the paper's experiments (section IV): a 5 cm cylinder with force "
        "pads, moved clockwise along a horizontal circle of 0.1 m radius while a haptic "
        "interface renders a mass. The model (`ifdt_cli/simulate.py`): the pad forces sum to "
        "mass x acceleration; each pad's share of that resultant follows how well its normal "
        "points along it; a squeeze in the null space of the grasp matrix (2 N per pad, +-20%, "
        "more where a pad would otherwise slip) adds no net force; each sensor has its own "
        "clock (rate within +-2%, start up to 5 ms late, jitter) and 0.02 N noise, and records "
        "in its pad frame. Every MCAP embeds its layout as metadata record `ifdt.layout` and "
        "the simulation settings as `ifdt.simulation`; every CSV has a sidecar "
        "`<stem>.layout.yaml`.",
        "",
        "Made by (from the repository root, writes all of them and this README):",
        "",
        f"    {COMMAND}",
        "",
        "| file | what it is |",
        "|---|---|",
    ]
    lines += [f"| `{s.file}` | {s.what} |" for s in SAMPLES]
    lines += ["", "Each file is, in Python:", ""]
    for s in SAMPLES:
        layout = f"load_layout({s.layout!r})"
        lines.append(f"- `{s.file}`: `write_log('sample_logs/{s.file}', simulate_trial({layout}"
                     f"{_args(s.simulation)}), {layout}{_args(s.writer)})`")
    lines += ["", "with `from ifdt_cli.layout import load_layout`, `from ifdt_cli.simulate import "
              "simulate_trial`, `from ifdt_cli.io import write_log`. Other settings are the "
              "defaults of `simulate_trial` (circle_radius_m=0.1, grip_n=2.0, noise_n=0.02, "
              "clock_jitter=True).", ""]
    return "\n".join(lines)


def main(argv: list[str]) -> None:
    folder = Path(argv[1]) if len(argv) > 1 else ROOT / "sample_logs"
    for path in make(folder):
        print(f"{path.relative_to(folder.parent) if folder.parent in path.parents else path}  "
              f"{path.stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main(sys.argv)
