from __future__ import annotations

import pytest

from shared import Keys


def test_topic_keys_under_the_default_prefix() -> None:
    keys = Keys()
    assert keys.frame("car-1") == "codriver/car-1/frame"
    assert keys.instruction("car-1") == "codriver/car-1/instruction"
    assert keys.telemetry("car-1") == "codriver/car-1/telemetry"
    assert keys.control("car-1") == "codriver/car-1/control"
    assert keys.all_of("frame") == "codriver/*/frame"
    assert keys.advisor_token("gpu-0") == "codriver/@advisor/gpu-0"
    assert keys.vehicle_token("car-1") == "codriver/@vehicle/car-1"


def test_custom_prefix_and_reading_a_key_back() -> None:
    keys = Keys("lab/fleet-a")
    assert keys.frame("c7") == "lab/fleet-a/c7/frame"
    assert keys.vehicle_of("lab/fleet-a/c7/frame", "frame") == "c7"
    assert keys.vehicle_of("lab/fleet-a/c7/frame", "instruction") is None
    assert keys.vehicle_of("codriver/c7/frame", "frame") is None
    assert keys.vehicle_of("lab/fleet-a/a/b/frame", "frame") is None


@pytest.mark.parametrize("bad", ["", "car/1", "car*", "x" * 65, "$car", "car 1"])
def test_ids_that_would_break_a_key_are_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="vehicle id"):
        Keys().frame(bad)


@pytest.mark.parametrize("bad", ["", "/codriver", "a//b", "a/*", "a/"])
def test_bad_prefixes_are_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="prefix"):
        Keys(bad)
