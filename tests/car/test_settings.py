"""The car's settings are declared once: every command takes them from DriveSettings, and a
setting not given has the same default everywhere."""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

import pytest

from phone_side.car.drive_cli import settings_from_args
from phone_side.car.settings import DriveSettings
from phone_side.cli import build_parser
from phone_side.lab.evaluation.settings import TrialSettings
from phone_side.lab.evaluation.suite import paper_suite, single_batch
from shared import declared, given_settings

NAMES = {item.name for item in declared(DriveSettings)}


def _command(name: str) -> argparse.ArgumentParser:
    parser = build_parser()
    (subparsers,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    command: argparse.ArgumentParser = subparsers.choices[name]
    return command


@pytest.mark.parametrize(
    ("command", "left_out"),
    [
        ("drive", set()),
        ("demo", set()),
        ("record", {"policy", "threads"}),  # a person drives
        ("eval", {"telemetry_hz", "max_missed_deadlines"}),  # simulation time, no telemetry
    ],
)
def test_each_command_builds_its_car_flags_from_the_one_declaration(
    command: str, left_out: set[str]
) -> None:
    actions = [a for a in _command(command)._actions if a.dest in NAMES]
    assert {a.dest for a in actions} == NAMES - left_out
    flags = {item.name: item.flag for item in declared(DriveSettings)}
    for action in actions:
        assert action.option_strings == [flags[action.dest]]
        assert action.default is argparse.SUPPRESS  # the default lives in DriveSettings only


def test_a_setting_not_given_has_the_one_default_everywhere() -> None:
    parser = build_parser()
    drive = parser.parse_args(["drive"])
    assert settings_from_args(drive, advise=True) == DriveSettings()
    demo = parser.parse_args(["demo"])
    assert DriveSettings(**given_settings(DriveSettings, demo)) == DriveSettings()
    batch = single_batch(parser.parse_args(["eval", "--scenario", "zigzag"]))
    assert batch.settings.driving == DriveSettings() == TrialSettings("zigzag").driving


def test_a_given_flag_reaches_drive_and_eval_alike() -> None:
    parser = build_parser()
    argv = ["--max-age", "3.5", "--inflight", "4", "--full-speed-age", "2"]
    drive = settings_from_args(parser.parse_args(["drive", *argv]), advise=True)
    batch = single_batch(parser.parse_args(["eval", "--scenario", "zigzag", *argv]))
    assert drive == batch.settings.driving
    assert (drive.max_age_s, drive.inflight, drive.full_speed_age_s) == (3.5, 4, 2.0)


def test_out_of_range_values_are_refused_with_the_flag_named() -> None:
    cases: list[tuple[str, Any]] = [
        ("max_age_s", 0.0), ("jpeg_quality", 0), ("threads", 0), ("wait_reach_m", 0.0),
        ("wait_reach_m", float("nan")),
    ]  # fmt: skip
    for name, value in cases:
        flag = next(item.flag for item in declared(DriveSettings) if item.name == name)
        with pytest.raises(ValueError, match=flag):
            replace(DriveSettings(), **{name: value})


def test_the_deadline_stop_defaults_by_platform() -> None:
    assert DriveSettings().missed_deadlines_limit(stepped=False) == 5
    assert DriveSettings().missed_deadlines_limit(stepped=True) == 0
    assert DriveSettings(max_missed_deadlines=2).missed_deadlines_limit(stepped=True) == 2


def test_the_eval_table_names_every_setting_given() -> None:
    parser = build_parser()
    argv = ["eval", "--scenario", "zigzag", "--advisor", "server", "--backend", "oracle",
            "--latency", "2", "--max-age", "3.5", "--inflight", "4"]  # fmt: skip
    assert single_batch(parser.parse_args(argv)).name == (
        "zigzag oracle, latency 2 s, inflight 4, max-age 3.5 s"
    )
    assert single_batch(parser.parse_args(["eval", "--scenario", "S010"])).name == "S010 vision"


def test_the_paper_suite_puts_the_advisor_under_test_beside_the_oracle() -> None:
    parser = build_parser()
    names = [b.name for b in paper_suite(parser.parse_args(["eval", "--suite", "paper"]))]
    assert "zigzag vision" in names and "zigzag oracle" in names and "zigzag none" in names
    argv = ["eval", "--suite", "paper", "--backend", "openai", "--model", "qwen2.5-vl-3b"]
    batches = paper_suite(parser.parse_args(argv))
    names = [b.name for b in batches]
    assert "zigzag openai" in names and "zigzag openai latency 2s" in names
    assert not any("vision" in name for name in names)
    assert {b.backend for b in batches} == {None, "openai", "oracle"}
