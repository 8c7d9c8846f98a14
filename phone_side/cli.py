"""`codriver-car`: the car client's command line. Each subcommand lives in its own module."""

from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys
import threading

# Modules that each define `register(subparsers)`, adding one subcommand whose parser sets
# `func=<callable(args) -> int>`. They keep heavy imports (torch, pybullet) inside that callable,
# so `--help` stays fast and a car without the simulator still starts.
SUBCOMMAND_MODULES: tuple[str, ...] = (
    "phone_side.policy.train_cli",
    "phone_side.policy.export_cli",
    "phone_side.openbot_import",
    "phone_side.sim.collect",
    "phone_side.sim.cli",
    "phone_side.drive_cli",
    "phone_side.record_cli",
    "phone_side.evaluation.eval_cli",
    "phone_side.evaluation.demo",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="codriver-car",
        description="The codriver car client: drive (real car or simulator), collect and record "
        "data, train and export the policy, evaluate in simulation.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG level")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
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
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
