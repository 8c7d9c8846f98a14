"""The vision backend on simulator frames: it always answers or says why, the same frame gets
the same answer, and (the issue's target) it agrees with the oracle on >= 95 % of the frames
where a decision matters. The full figure: `python -m bench.vision_agreement`."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from advisor_server.backends import Advice, AdviceRequest
from advisor_server.backends.vision import VisionBackend
from advisor_server.freespace import Analysis, analyse
from phone_side.lab.sim.labelled import LabelledFrame, oracle_frames
from shared import Command, decode_jpeg, encode_jpeg

pytest.importorskip("pybullet")


@pytest.fixture(scope="module")
def sim_frames() -> list[LabelledFrame]:
    return [
        frame
        for scenario in ("S110", "S011", "zigzag")
        for frame in oracle_frames(scenario, seed=0, every=8)
    ]


def test_answers_are_commands_or_reasons_and_deterministic(sim_frames: list[LabelledFrame]) -> None:
    for frame in sim_frames[:20]:
        first, second = analyse(frame.rgb), analyse(frame.rgb.copy())
        assert first == second
        assert (first.command is None) == (first.reason is not None)
        assert 0.0 <= first.confidence <= 1.0


def test_backend_wraps_the_analysis(sim_frames: list[LabelledFrame]) -> None:
    # a frame that sees the next group too, so the answer's next decision is passed on
    rgb = next(
        f.rgb for f in sim_frames if analyse(decode_jpeg(encode_jpeg(f.rgb, 85))).then_command
    )

    async def ask() -> Advice:
        backend = VisionBackend(workers=1)
        try:
            jpeg = encode_jpeg(rgb, 85)
            return await backend.advise(AdviceRequest(jpeg, decode_jpeg(jpeg), "unused"))
        finally:
            await backend.close()

    advice = asyncio.run(ask())
    assert advice.text  # the geometric chain of thought, in words
    result = analyse(decode_jpeg(encode_jpeg(rgb, 85)))
    assert advice.valid_for_m == result.holds_for_m
    assert advice.then_command is not None
    assert (advice.then_command, advice.then_valid_for_m) == (
        result.then_command, result.then_holds_for_m,
    )  # fmt: skip


def test_a_side_holds_until_its_group_is_passed(sim_frames: list[LabelledFrame]) -> None:
    """A LEFT / RIGHT says how far it holds, near the oracle's span (its group's far edge and
    the car's length, measured on the floor); a MIDDLE leaves it to the car."""
    spans = [
        (frame.valid_for_m, result.holds_for_m)
        for frame in sim_frames
        if frame.category == "decide" and (result := analyse(frame.rgb)).command is frame.command
    ]
    assert len(spans) >= 20
    errors = np.array([held - truth for truth, held in spans if held is not None])
    assert len(errors) == len(spans)
    assert np.abs(errors).max() < 0.4 and -0.1 < np.median(errors) < 0.3
    middle = [analyse(f.rgb) for f in sim_frames if f.category == "middle"]
    assert all(r.holds_for_m is None for r in middle if r.command is Command.MIDDLE)
    assert all(r.then_command is None for r in middle if r.command is Command.MIDDLE)


def test_blank_and_noise_frames_do_not_crash() -> None:
    rng = np.random.default_rng(0)
    for rgb in (
        np.zeros((160, 320, 3), np.uint8),
        np.full((160, 320, 3), 255, np.uint8),
        rng.integers(0, 255, (160, 320, 3), dtype=np.uint8),
        rng.integers(0, 255, (7, 9, 3), dtype=np.uint8),
    ):
        result = analyse(rgb)
        assert (result.command is None) == (result.reason is not None)


def test_agrees_with_the_oracle_where_it_matters(sim_frames: list[LabelledFrame]) -> None:
    decide = [frame for frame in sim_frames if frame.category == "decide"]
    agree = sum(analyse(frame.rgb).command is frame.command for frame in decide)
    assert len(decide) >= 20
    assert agree / len(decide) >= 0.95


def test_says_middle_when_nothing_blocks(sim_frames: list[LabelledFrame]) -> None:
    """Past the obstacles the end wall (floor-coloured, no baseboard) and the bins along the
    walls are not a group to pass."""
    middle = [frame.rgb for frame in sim_frames if frame.category == "middle"]
    agree = sum(analyse(rgb).command is Command.MIDDLE for rgb in middle)
    assert len(middle) >= 10
    assert agree / len(middle) >= 0.9


def test_reports_the_geometry_it_decided_on(sim_frames: list[LabelledFrame]) -> None:
    frame = next(f for f in sim_frames if f.category == "decide")
    truth = frame.command
    result = analyse(frame.rgb)
    assert result.command is truth
    assert result.left_gap_m is not None and result.right_gap_m is not None
    assert result.hallway_width_m is not None and 1.5 < result.hallway_width_m < 4.0
    assert result.blobs
    assert truth.value in result.explain()


def test_the_frames_camera_geometry_measures_the_floor() -> None:
    """A phone frame (640x480, 101 degrees) read with the geometry it carries puts the cone
    where it is; read as the simulator's 90-degree camera it would be misplaced."""
    from advisor_server.backends.vision import params_for
    from advisor_server.freespace import Params
    from phone_side.lab.sim.hallway_sim import HallwaySim

    camera = {"hfov_deg": 101.0, "height_m": 0.18, "pitch_deg": -6.0}
    params = params_for(Params(), camera)
    assert (params.fov_deg, params.camera_height_m, params.camera_pitch_down_deg) == (
        101.0, 0.18, 6.0,
    )  # fmt: skip
    assert params_for(Params(), None) == Params()
    with HallwaySim("S010", camera="iphone") as sim:
        rgb = sim.reset(0)
        truth = 2.46 - (sim.pose[0] + sim.car.half_length_m)  # the cone's near edge, ahead
        oracle = sim.oracle_command()

    async def ask(geometry: dict[str, float] | None) -> Advice:
        backend = VisionBackend(workers=1)
        try:
            jpeg = encode_jpeg(rgb, 85)
            request = AdviceRequest(jpeg, decode_jpeg(jpeg), "unused", camera=geometry)
            return await backend.advise(request)
        finally:
            await backend.close()

    assert asyncio.run(ask(camera)).command is oracle
    measured = analyse(rgb, params).blobs
    assert measured and abs(min(b.ahead_m for b in measured) - truth) < 0.3


@pytest.mark.parametrize("pitch_deg", [-10.0, -3.0])
def test_a_mount_pitched_otherwise_is_measured_from_the_vanishing_point(pitch_deg: float) -> None:
    """The car says its phone looks 6 degrees down, but the mount tilts it to `pitch_deg`:
    the walls' feet meet on the horizon, which gives the real pitch, and the cone is put
    where it is. A mount as given keeps the given pitch."""
    import dataclasses

    from advisor_server.backends.vision import params_for
    from advisor_server.freespace import Params
    from phone_side.lab.sim.hallway_sim import HallwaySim
    from phone_side.lab.sim.scenario import CameraMount, load_scenario

    given = params_for(Params(), {"hfov_deg": 101.0, "height_m": 0.18, "pitch_deg": -6.0})

    def frame(pitch: float) -> tuple[np.ndarray, float]:
        scene = dataclasses.replace(load_scenario("S010"), camera=CameraMount(pitch_deg=pitch))
        with HallwaySim(scene, camera="iphone") as sim:
            rgb = sim.reset(0)
            return rgb, 2.46 - (sim.pose[0] + sim.car.half_length_m)  # the cone, ahead

    rgb, truth = frame(pitch_deg)
    result = analyse(rgb, given)
    assert result.pitch_down_deg is not None and abs(result.pitch_down_deg + pitch_deg) < 0.5
    assert result.blobs and abs(min(b.ahead_m for b in result.blobs) - truth) < 0.3
    assert analyse(frame(-6.0)[0], given).pitch_down_deg == 6.0


def test_the_backend_calibrates_each_cars_pitch_over_its_frames() -> None:
    """A mount 1.5 degrees off the pitch the car gives is within one frame's own error, so a
    frame alone keeps the given pitch and puts the cone too far; after a few frames the car's
    calibrated pitch puts it where it is, for that car and camera only."""
    import dataclasses

    from advisor_server.backends.vision import params_for
    from advisor_server.calibration import MIN_ESTIMATES
    from advisor_server.freespace import Params
    from phone_side.lab.sim.hallway_sim import HallwaySim
    from phone_side.lab.sim.scenario import CameraMount, load_scenario

    camera = {"hfov_deg": 101.0, "height_m": 0.18, "pitch_deg": -6.0}
    given = params_for(Params(), camera)
    scene = dataclasses.replace(load_scenario("S010"), camera=CameraMount(pitch_deg=-7.5))
    with HallwaySim(scene, camera="iphone") as sim:
        jpeg = encode_jpeg(sim.reset(0), 85)
        truth = 2.46 - (sim.pose[0] + sim.car.half_length_m)  # the cone, ahead
    rgb = decode_jpeg(jpeg)
    alone = analyse(rgb, given)
    assert alone.pitch_down_deg == 6.0 and alone.horizon_pitch_deg is not None
    assert abs(alone.horizon_pitch_deg - 7.5) < 0.5
    calibrated = analyse(rgb, given, alone.horizon_pitch_deg)

    def nearest(result: Analysis) -> float:
        return min(b.ahead_m for b in result.blobs)

    assert abs(nearest(alone) - truth) > 0.3 and abs(nearest(calibrated) - truth) < 0.2

    async def ask() -> list[Advice]:
        backend = VisionBackend(workers=1)
        try:
            answers = []
            for vehicle in ["car-1"] * (MIN_ESTIMATES + 1) + ["car-2"]:
                request = AdviceRequest(jpeg, rgb, "unused", camera=camera, vehicle=vehicle)
                answers.append(await backend.advise(request))
            return answers
        finally:
            await backend.close()

    answers = asyncio.run(ask())
    assert all(a.valid_for_m == alone.holds_for_m for a in answers[:MIN_ESTIMATES])
    assert answers[MIN_ESTIMATES].valid_for_m == calibrated.holds_for_m != alone.holds_for_m
    assert answers[-1].valid_for_m == alone.holds_for_m, "another car is not calibrated yet"


def test_a_checker_floors_dark_squares_are_floor() -> None:
    """A floor of two looks (light and dark squares) is floor in both; a wall of another
    colour above it is not."""
    from advisor_server.freespace import Params, non_floor_mask

    rgb = np.zeros((160, 320, 3), np.uint8)
    rgb[:60] = (150, 120, 170)  # a lavender wall
    rows, cols = np.mgrid[60:160, 0:320]
    light = ((rows // 20 + cols // 40) % 2).astype(bool)
    rgb[60:][light] = (190, 190, 185)
    rgb[60:][~light] = (105, 105, 102)
    not_floor, _, _ = non_floor_mask(rgb, Params())
    assert not_floor[:55].mean() > 0.95
    assert not_floor[65:].mean() < 0.02


def _decide(*blobs: tuple[float, float, float]) -> Analysis:
    """decide() on obstacles given as (ahead, y_lo, y_hi) metres in a straight 2.4 m hallway."""
    from advisor_server.freespace import Blob, GroundCamera, Hallway, Params, decide

    hallway = Hallway(0.0, 1.2, -1.2, 8.0, 2)
    found = [Blob(lo, hi, ahead, 0) for ahead, lo, hi in blobs]
    return decide(found, hallway, GroundCamera(640, 480, Params(fov_deg=101.0)), Params())


def test_names_the_next_blocking_group_in_sight() -> None:
    """Two groups ahead: the near one decides, the far one is the next decision, holding from
    where the first is passed until the car is past it too."""
    result = _decide((1.5, 0.1, 0.8), (4.8, -0.7, -0.1))  # left of the centre, then right
    assert result.command is Command.RIGHT and result.then_command is Command.LEFT
    assert result.explain().endswith("RIGHT; then LEFT past the next group")
    assert result.holds_for_m is not None and result.then_holds_for_m is not None
    assert 1.5 < result.holds_for_m < 4.8 < result.then_holds_for_m


def test_names_no_next_decision_out_of_sight_or_past_the_end_wall() -> None:
    assert _decide((1.5, 0.1, 0.8)).then_command is None  # nothing beyond
    assert _decide((1.5, 0.1, 0.8), (6.5, -0.7, -0.1)).then_command is None  # past 6 m
    end_wall = (5.0, -1.2, 1.2)  # across the whole hallway
    assert _decide((1.5, 0.1, 0.8), end_wall).then_command is None
    far_first = _decide((4.5, 0.1, 0.8), (5.5, -0.7, -0.1))  # the first beyond the look-ahead
    assert far_first.command is Command.MIDDLE and far_first.then_command is None
