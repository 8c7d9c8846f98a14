"""`codriver-car plot-latency`: success and time to goal against latency over several eval runs,
one folder per latency (the generalization split at 0, 2, 4 and 8 s, say), beside the paper's
VLM latencies and the anchor's figure. A suite run at one latency holds one batch per scene;
its batches of one advisor are pooled, and so are folders of the same split at the same latency
(scene sets 0 and 1 of val: 80 scenes)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from phone_side.lab.evaluation.stats import Summary, pooled


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "plot-latency",
        help="success and time to goal against latency over eval runs (one folder a latency)",
        description=__doc__,
    )
    p.add_argument("runs", nargs="+", type=Path, metavar="DIR", help="eval --out folders")
    p.add_argument("--backend", default="oracle", help="the advisor whose batches to pool")
    p.add_argument("--out", type=Path, required=True, metavar="PNG", help="the picture to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from phone_side.lab.evaluation.report import plot_latency_sweep

    try:
        points = pooled_points(args.runs, args.backend)
    except ValueError as err:
        print(f"plot-latency: {err}")
        return 2
    for series, latency_s, summary in sorted(points):
        mean = "-" if summary.mean_time_s is None else f"{summary.mean_time_s:.1f} s"
        print(f"{series} at {latency_s:g} s: {summary.successes}/{summary.trials}, {mean}")
    plot_latency_sweep(args.out, points, "success rate over the scenes (95 % CI)")
    print(f"wrote {args.out}")
    return 0


def pooled_points(folders: Sequence[Path], backend: str) -> list[tuple[str, float, Summary]]:
    """(series, latency, pooled summary): a series is a split (or a scenario) and the advisor,
    with the latency's 90th percentile where it was drawn."""
    pools: dict[tuple[str, float], list[Summary]] = {}
    for folder in folders:
        for series, latency_s, summary in _batches(folder, backend):
            pools.setdefault((series, latency_s), []).append(summary)
    return [(series, latency_s, pooled(group)) for (series, latency_s), group in pools.items()]


def _batches(folder: Path, backend: str) -> list[tuple[str, float, Summary]]:
    from phone_side.lab.sim.generate import SPLITS

    path = folder / "results.json"
    try:
        points = []
        for batch in json.loads(path.read_text())["batches"]:
            if batch["backend"] != backend:
                continue
            settings = batch["settings"]
            scene = Path(settings["scenario"]).stem
            split = scene.split("-", 1)[0]
            p90 = settings["latency_p90_s"]
            series = f"{split if split in SPLITS else scene} {backend}"
            series += f", lognormal to p90 {p90:g} s" if p90 is not None else ""
            points.append((series, float(settings["latency_s"]), Summary.from_json(batch)))
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not an eval's results ({err})") from None
    if not points:
        raise ValueError(f"{path}: no batch with the {backend} advisor")
    return points
