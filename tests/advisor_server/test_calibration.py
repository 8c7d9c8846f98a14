"""The pitch calibration: a median of the newest estimates per camera, once there are enough."""

from __future__ import annotations

import pytest

from advisor_server.calibration import (
    KEPT_CAMERAS,
    KEPT_ESTIMATES,
    MIN_ESTIMATES,
    PitchCalibration,
)


def test_the_median_once_enough_frames_gave_an_estimate() -> None:
    calibration = PitchCalibration()
    for k in range(MIN_ESTIMATES - 1):
        calibration.add("car", 7.0 + (k % 2))
        calibration.add("car", None)  # a frame without its own estimate counts for nothing
    assert calibration.pitch_down_deg("car") is None
    calibration.add("car", 30.0)  # one wild estimate does not move the median far
    assert calibration.pitch_down_deg("car") == pytest.approx(8.0)
    assert calibration.pitch_down_deg("another car") is None


def test_estimates_that_disagree_calibrate_nothing_until_most_agree() -> None:
    """A backlit zigzag drive's first estimates: 3.5, 3.2, 2.0, 2.0 and 1.2 degrees where
    the mount is at 6. Their median would be used on every frame, where each frame alone
    uses only its own."""
    calibration = PitchCalibration()
    for pitch in (3.5, 3.2, 2.0, 2.0, 1.2):
        calibration.add("car", pitch)
    assert calibration.pitch_down_deg("car") is None
    for _ in range(15):
        calibration.add("car", 6.0)
    assert calibration.pitch_down_deg("car") == 6.0


def test_estimates_as_rough_as_one_frames_own_calibrate_nothing() -> None:
    """Spread as widely as one frame's own error (about 2.5 degrees), the median is no better
    than a frame alone."""
    calibration = PitchCalibration()
    for k in range(KEPT_ESTIMATES):
        calibration.add("car", 6.0 + 2.5 * (k % 4) / 3 - 1.25)  # evenly over 4.75-7.25
    assert calibration.pitch_down_deg("car") is None


def test_only_the_newest_estimates_count_so_a_remounted_phone_is_followed() -> None:
    calibration = PitchCalibration()
    for _ in range(KEPT_ESTIMATES):
        calibration.add("car", 6.0)
    for _ in range(KEPT_ESTIMATES // 2 + 1):
        calibration.add("car", 9.0)
    assert calibration.pitch_down_deg("car") is None, "old and new mount disagree"
    for _ in range(KEPT_ESTIMATES // 4):
        calibration.add("car", 9.0)
    assert calibration.pitch_down_deg("car") == 9.0


def test_the_least_recently_seen_camera_is_forgotten_first() -> None:
    calibration = PitchCalibration()
    for camera in range(KEPT_CAMERAS):
        for _ in range(MIN_ESTIMATES):
            calibration.add(camera, 5.0)
    calibration.add(0, 5.0)  # seen again: now the most recent
    calibration.add("new", 5.0)
    assert calibration.pitch_down_deg(0) == 5.0
    assert calibration.pitch_down_deg(1) is None, "the least recently seen went"
