"""`codriver-car export MODEL --format torchscript|onnx`: export with a parity check."""

from __future__ import annotations

import argparse
from typing import Any

PARITY_TOLERANCE = 1e-4


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "export",
        help="export the policy to TorchScript or ONNX (with a parity check)",
        description="Export MODEL for phones and other runtimes. Input: (B, 160, 320, 3) uint8 "
        "RGB after the camera profile; outputs V (B, 3, 2) and p (B, 3). Exits 1 if the exported "
        f"model differs from PyTorch by more than {PARITY_TOLERANCE}.",
    )
    p.add_argument("model", help="policy checkpoint (.pt)")
    p.add_argument("--format", required=True, choices=["torchscript", "onnx"])
    p.add_argument("--out", help="output file (default: MODEL with .ts or .onnx)")
    p.add_argument(
        "--mirror", choices=["off", "decision"],
        help="decision: the graph decides on the layout and its mirror, for a car driving "
        "with --mirror decision; off: for --mirror off or average (default: as the car drives "
        "by default)",
    )  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from phone_side.car.policy.files import CheckpointError
    from phone_side.lab.training.export import export_policy

    try:
        path, diff = export_policy(
            args.model, args.format, args.out,
            mirror_decision=None if args.mirror is None else args.mirror == "decision",
        )  # fmt: skip
    except CheckpointError as e:
        print(f"error: {e}")
        return 2
    ok = diff <= PARITY_TOLERANCE
    print(f"wrote {path}; parity max abs diff {diff:.3g} ({'ok' if ok else 'TOO LARGE'})")
    return 0 if ok else 1
