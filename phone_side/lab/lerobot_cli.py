"""`codriver-car export-lerobot` and `import-lerobot`: our route dataset to LeRobotDataset v3.0
and back (docs/dataset.md#lerobot-datasets).

pyarrow and PyAV are imported only when one of the two runs, so `--help` stays fast and a car
install without them still starts (a missing one is one line, from `phone_side.cli`).
"""

from __future__ import annotations

import argparse
from typing import Any


def _fps(text: str) -> int:
    """--fps: a whole number of frames per second, as LeRobot's info.json keeps it."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if not 1 <= value <= 1000:
        raise argparse.ArgumentTypeError(f"must be in 1..1000, got {value}")
    return value


def register(subparsers: Any) -> None:
    export = subparsers.add_parser(
        "export-lerobot",
        help="write a route dataset as a LeRobotDataset v3.0",
        description="Write the complete routes of DATASET_DIR as a LeRobotDataset v3.0 in a new "
        "folder OUT_DIR: one episode per route, the route label as the task, action = "
        "[steering, throttle], the camera as an AV1 video (docs/dataset.md#lerobot-datasets).",
    )
    export.add_argument("dataset", metavar="DATASET_DIR", help="route dataset to read")
    export.add_argument("--out", required=True, metavar="OUT_DIR", help="new folder to write")
    export.add_argument(
        "--fps",
        type=_fps,
        metavar="N",
        help="resample every route to this rate (nearest frame); default: keep every frame, "
        "at the dataset's median rate",
    )
    export.add_argument("--repo-id", metavar="NAME", help="owner/name that titles the card")
    export.set_defaults(func=run_export)

    back = subparsers.add_parser(
        "import-lerobot",
        help="read a LeRobotDataset v3.0 into a route dataset",
        description="Write every episode of the LeRobotDataset v3.0 in LEROBOT_DIR as a route "
        "in a new folder DATASET_DIR; each episode's task must name a route label "
        "(docs/dataset.md#lerobot-datasets).",
    )
    back.add_argument("lerobot", metavar="LEROBOT_DIR", help="LeRobot dataset folder to read")
    back.add_argument("--out", required=True, metavar="DATASET_DIR", help="new folder to write")
    back.add_argument("--camera", help="video feature to read when there are several")
    back.set_defaults(func=run_import)


def run_export(args: argparse.Namespace) -> int:
    from phone_side.lab.lerobot.export import export_lerobot

    report = export_lerobot(args.dataset, args.out, fps=args.fps, repo_id=args.repo_id)
    print(report.summary())
    return 0


def run_import(args: argparse.Namespace) -> int:
    from phone_side.lab.lerobot.importer import import_lerobot

    report = import_lerobot(args.lerobot, args.out, camera=args.camera)
    print(report.summary())
    return 0
