"""How often the vision backend agrees with the simulator's oracle.

Drives the expert (following the oracle) through each scenario, samples frames, JPEG-encodes
them as the car would, and runs the vision analysis. Frames are scored in two groups
(phone_side.lab.sim.labelled): `decide` (the next blocking group's near edge is 0.3-3.0 m
ahead: LEFT or RIGHT matters) and `middle` (no blocking group within the oracle's look-ahead).
`--lighting dim,backlight` runs the same drives under other lighting presets too (rows per
preset). `--split test` scores the generalization suite's generated scenes instead (one drive
each, the phone rig, the geometry the car sends with each frame) over all frames, `other`
(a group nearer than 0.3 m or being passed) included. Where the first command is right, the
next decision (then_command) is compared with the oracle's too. Each drive calibrates the
camera's pitch over its frames, as the server does per car (advisor_server.calibration); the
agreement of each frame analysed alone, as before that, is the baseline beside it. `--json`
adds one JSON line; it also reports the analysis time per frame. `--cache DIR` keeps the drives'
frames there, so a second run scores the same frames in a fraction of the time: driving is
most of it.

    python -m bench.vision_agreement [--seeds 4] [--every 3] [--scenarios S010,S110,S011,zigzag]
                                     [--lighting normal,dim,backlight] [--split val|test]
                                     [--cache DIR]
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from advisor_server.backends.vision import params_for
from advisor_server.calibration import PitchCalibration
from advisor_server.freespace import Params, analyse
from bench.report import add_json_flag, emit_json
from phone_side.car.camera_profiles import get_profile
from phone_side.lab.sim.frame_cache import labelled_frames
from shared import Command

CATEGORIES = ("decide", "middle", "other")


def measure(
    scenarios: list[str],
    seeds: int,
    every: int,
    lightings: tuple[str | None, ...] = ("normal",),
    camera: str = "sim",
    every_frame: bool = False,
    cache: Path | None = None,
) -> dict[str, Any]:
    counts: dict[tuple[str, str, str], list[int]] = collections.defaultdict(lambda: [0, 0])
    # per category, (agreeing, all) frames with each frame analysed alone: the baseline
    alone: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0])
    # the next decision where the first is right: (the oracle's, the analysis's), "-" for none
    then: collections.Counter[tuple[str, str]] = collections.Counter()
    seconds, analysed = 0.0, 0
    # what the car sends with each frame: its profile's FOV on the default mount
    params = params_for(Params(), get_profile(camera).geometry(0.18, -6.0))
    for lighting in lightings:
        for scenario in scenarios:
            for seed in range(seeds):
                frames = labelled_frames(
                    cache, scenario, seed, every, lighting, camera, every_frame
                )
                pitch = PitchCalibration()  # one car, one mount: one drive
                for frame in frames:
                    category, truth, rgb = frame.category, frame.command, frame.rgb
                    start = time.perf_counter()
                    analysis = analyse(rgb, params, pitch.pitch_down_deg(None))
                    seconds += time.perf_counter() - start
                    analysed += 1
                    pitch.add(None, analysis.horizon_pitch_deg)
                    alone[category][0] += analyse(rgb, params).command is truth
                    alone[category][1] += 1
                    command = analysis.command
                    if command is truth:
                        then[(_word(frame.then_command), _word(analysis.then_command))] += 1
                    cell = counts[(lighting or "scene's", Path(scenario).stem, category)]
                    cell[0] += command is truth
                    cell[1] += 1
    rows: list[dict[str, Any]] = [
        {
            "lighting": light,
            "scenario": s,
            "frames": c,
            "category": k,
            "agree": a,
            "rate": round(a / c, 3),
        }
        for (light, s, k), (a, c) in sorted(counts.items())
    ]
    totals: dict[str, dict[str, float | None]] = {}
    for lighting in sorted({r["lighting"] for r in rows}):
        totals[lighting] = {}
        for category in (*CATEGORIES, "all"):
            picked = [
                r for r in rows
                if category in (r["category"], "all") and r["lighting"] == lighting
            ]  # fmt: skip
            seen = sum(r["frames"] for r in picked)
            agree = sum(r["agree"] for r in picked)
            totals[lighting][category] = round(agree / seen, 3) if seen else None
    alone_rates = {category: round(a / c, 3) for category, (a, c) in sorted(alone.items())}
    ms = round(1000 * seconds / max(analysed, 1), 2)
    return {
        "rows": rows, "totals": totals, "then": _then_totals(then), "seeds": seeds,
        "every": every, "ms_per_frame": ms, "frame_alone": alone_rates,
    }  # fmt: skip


def _word(command: Command | None) -> str:
    return "-" if command is None else command.value


def _then_totals(then: collections.Counter[tuple[str, str]]) -> dict[str, int]:
    """Where the first command is right: how the next decision compares with the oracle's
    (the oracle names one where its group is within 6 m; the analysis, a blocking group)."""
    sides = ("LEFT", "RIGHT")

    def count(rule: Callable[[str, str], bool]) -> int:
        return sum(n for (oracle, analysis), n in then.items() if rule(oracle, analysis))

    return {
        "oracle_side_right": count(lambda o, a: o in sides and a == o),
        "oracle_side_wrong": count(lambda o, a: o in sides and a in sides and a != o),
        "oracle_side_none": count(lambda o, a: o in sides and a == "-"),
        "oracle_middle_side": count(lambda o, a: o == "MIDDLE" and a != "-"),
        "oracle_none_side": count(lambda o, a: o == "-" and a != "-"),
        "first_right": sum(then.values()),
    }


def measure_split(split: str, every: int, cache: Path | None = None) -> dict[str, Any]:
    """One oracle drive through each of the generalization suite's scenes of `split`, seen by
    the phone rig, every frame scored."""
    import tempfile

    from phone_side.lab.evaluation.suite import GENERALIZATION_SCENES
    from phone_side.lab.sim.generate import write_scenes

    with tempfile.TemporaryDirectory(prefix="codriver-scenes-") as tmp:
        paths = [
            str(path)
            for family, count in GENERALIZATION_SCENES
            for path in write_scenes(Path(tmp), family, split, range(count))
        ]
        return measure(paths, 1, every, (None,), camera="iphone", every_frame=True, cache=cache)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default="S010,S110,S011,zigzag")
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--every", type=int, default=3, help="sample every Nth control step")
    parser.add_argument("--lighting", default="normal", help="comma-separated lighting presets")
    parser.add_argument(
        "--split", choices=("val", "test"), help="the generalization suite's scenes instead"
    )
    parser.add_argument(
        "--cache", type=Path, metavar="DIR",
        help="keep the drives' frames here and reuse them (phone_side/lab/sim/frame_cache.py)",
    )  # fmt: skip
    add_json_flag(parser)
    args = parser.parse_args()
    if args.split:
        result = measure_split(args.split, args.every, args.cache)
    else:
        lightings = tuple(args.lighting.split(","))
        result = measure(
            args.scenarios.split(","), args.seeds, args.every, lightings, cache=args.cache
        )
    print(f"{'lighting':>9} {'scenario':>18} {'category':>8} {'frames':>6} {'agree':>6}")
    for row in result["rows"]:
        print(
            f"{row['lighting']:>9} {row['scenario']:>18} {row['category']:>8} "
            f"{row['frames']:>6} {row['rate']:>6.3f}"
        )
    for lighting, total in result["totals"].items():
        print(f"{lighting}: " + ", ".join(f"{k} {v}" for k, v in total.items()))
    print("each frame alone (no calibrated pitch), all lightings: " + ", ".join(
        f"{k} {v}" for k, v in result["frame_alone"].items()
    ))  # fmt: skip
    print("next decision, where the first is right: " + ", ".join(
        f"{k} {v}" for k, v in result["then"].items()
    ))  # fmt: skip
    print(f"analysis: {result['ms_per_frame']} ms per frame")
    emit_json(args, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
