"""`codriver-car`: the car's commands (`drive`, `record`) and the lab's (`demo`, `eval`, `sim`,
`collect`, `train`, `recipe`, `export`, `import-openbot`, `export-lerobot`, `import-lerobot`,
`judge`) behind one command line.

This module is the one place that joins the two: it hands the lab's simulator to `drive` and
`record` as a platform kind, so the car runtime itself never imports the lab. Each subcommand
module keeps its heavy imports (torch, PyBullet) inside the function it runs, so `--help` is
fast and a car without the lab's packages still drives.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

from phone_side.car import drive_cli, record_cli
from phone_side.lab import lerobot_cli, openbot_import
from phone_side.lab.evaluation import demo, eval_cli, latency_plot
from phone_side.lab.judging import judge_cli
from phone_side.lab.sim import cli as sim_cli
from phone_side.lab.sim import collect
from phone_side.lab.sim.platform import SIM
from phone_side.lab.training import export_cli, recipe, train_cli
from shared import CodriverError, missing_extra, missing_for


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="codriver-car",
        description="The codriver car client: drive (real car or simulator), record data; and "
        "the lab: demo, evaluate, simulate, collect, train and export the policy.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG level")
    subparsers = parser.add_subparsers(dest="subcommand", metavar="COMMAND", required=True)
    drive_cli.register(subparsers, platforms=[SIM], default="sim")
    record_cli.register(subparsers, platforms=[SIM], default="sim")
    car_commands = set(subparsers.choices)
    lab = (
        demo,
        eval_cli,
        latency_plot,
        sim_cli,
        collect,
        train_cli,
        recipe,
        export_cli,
        openbot_import,
        lerobot_cli,
        judge_cli,
    )
    for lab_command in lab:
        lab_command.register(subparsers)
    for name, command in subparsers.choices.items():
        command.set_defaults(extra=None if name in car_commands else "lab")
    return parser


def _exit_on_sigterm(signum: int, frame: object) -> None:
    """SIGTERM (systemd, kill) unwinds like Ctrl-C, so every `with` closes: the actuator
    stops the car, zenoh sessions close, a started advisor process is stopped."""
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _exit_on_sigterm)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    missing = missing_for(args.extra) if args.extra else []
    if missing:  # a lab command on a car install, say: one line, before anything starts
        print(
            f"codriver-car {args.subcommand}: error: it is a lab command, and this install lacks "
            f"{', '.join(missing)}: pip install -e '.[{args.extra}]'"
        )
        return 2
    try:
        return int(args.func(args))
    except CodriverError as err:  # what a user can fix: a file, a name, an endpoint
        print(f"codriver-car {args.subcommand}: error: {err}")
        return 2
    except ModuleNotFoundError as err:  # a command this install has not the packages for
        message = missing_extra(err)
        if message is None:
            raise
        print(f"codriver-car {args.subcommand}: error: {message}")
        return 2


if __name__ == "__main__":
    sys.exit(main())
