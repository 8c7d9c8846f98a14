"""`codriver-car sim`: the simulator's scenarios: `sim list`, `sim snapshot`, `sim generate`."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "sim", help="simulator tools: list scenarios, snapshot one, generate new ones"
    )
    tools = parser.add_subparsers(dest="sim_command", metavar="TOOL", required=True)
    tools.add_parser("list", help="list the built-in scenarios")
    snap = tools.add_parser("snapshot", help="PNG of the camera view and a top-down map")
    snap.add_argument("--scenario", required=True, help="built-in name or JSON path")
    snap.add_argument("--out", type=Path, required=True, help="PNG file to write")
    snap.add_argument("--seed", type=int, default=0)
    snap.add_argument(
        "--lighting",
        choices=("normal", "dim", "backlight", "coloured"),
        help="override the scenario's lighting",
    )
    snap.add_argument("--camera", choices=("sim", "iphone"), default="sim", help="camera rig")
    gen = tools.add_parser(
        "generate",
        help="write scenario files drawn from a family, a split and seeds",
        description="Scenes from the generator (docs/simulator.md, generated scenes): one JSON "
        "file per seed, <split>-<family>-<seed>.json. The splits never share seeds, and "
        "val/test use obstacle colours and kinds that train never does.",
    )
    gen.add_argument("--family", required=True, help="scene family; `--family list` lists them")
    gen.add_argument("--split", choices=("train", "val", "test"), default="train")
    gen.add_argument("--seeds", default="0-9", help="a range A-B (inclusive) or one seed")
    gen.add_argument("--out", type=Path, default=Path("scenes"), help="folder to write into")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """A bad scenario is a ScenarioError: one line and exit 2 (phone_side.cli)."""
    from phone_side.lab.sim.scenario import builtin_scenarios, load_scenario

    if args.sim_command == "list":
        for name in builtin_scenarios():
            print(f"{name:18s} {load_scenario(name).description}")
        return 0
    if args.sim_command == "generate":
        return _generate(args)
    from phone_side.lab.sim.snapshot import snapshot

    scenario = load_scenario(args.scenario)
    outcome = snapshot(scenario, args.out, args.seed, args.lighting, args.camera)
    print(f"wrote {args.out} (oracle expert: {outcome.kind if outcome else 'no result'})")
    return 0


def _generate(args: argparse.Namespace) -> int:
    from phone_side.lab.sim.generate import FAMILIES, GenerateError, write_scenes

    if args.family == "list":
        for name, family in FAMILIES.items():
            print(f"{name:10s} {family.description}")
        return 0
    first, _, last = args.seeds.partition("-")
    try:
        seeds = range(int(first), int(last or first) + 1)
    except ValueError:
        raise GenerateError(f"--seeds must be A-B or one number, got {args.seeds!r}") from None
    paths = write_scenes(args.out, args.family, args.split, seeds)
    print(f"wrote {len(paths)} scenes to {args.out}/ ({paths[0].name} ... {paths[-1].name})")
    return 0
