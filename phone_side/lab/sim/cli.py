"""`codriver-car sim`: look at the simulator's scenarios (`sim list`, `sim snapshot`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("sim", help="simulator tools: list scenarios, snapshot one")
    tools = parser.add_subparsers(dest="sim_command", metavar="TOOL", required=True)
    tools.add_parser("list", help="list the built-in scenarios")
    snap = tools.add_parser("snapshot", help="PNG of the camera view and a top-down map")
    snap.add_argument("--scenario", required=True, help="built-in name or JSON path")
    snap.add_argument("--out", type=Path, required=True, help="PNG file to write")
    snap.add_argument("--seed", type=int, default=0)
    snap.add_argument(
        "--lighting",
        choices=("normal", "dim", "backlight"),
        help="override the scenario's lighting",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """A bad scenario is a ScenarioError: one line and exit 2 (phone_side.cli)."""
    from phone_side.lab.sim.scenario import builtin_scenarios, load_scenario

    if args.sim_command == "list":
        for name in builtin_scenarios():
            print(f"{name:18s} {load_scenario(name).description}")
        return 0
    from phone_side.lab.sim.snapshot import snapshot

    outcome = snapshot(load_scenario(args.scenario), args.out, args.seed, args.lighting)
    print(f"wrote {args.out} (oracle expert: {outcome.kind if outcome else 'no result'})")
    return 0
