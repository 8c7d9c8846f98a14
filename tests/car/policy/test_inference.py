from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from phone_side.car.camera_profiles import PROFILES
from phone_side.car.policy.checkpoint import Checkpoint, save_checkpoint
from phone_side.car.policy.files import CheckpointError
from phone_side.car.policy.inference import DrivingPolicy
from phone_side.car.policy.model import PolicyNet
from shared import Command
from tests.policy_fixtures import TINY


@pytest.fixture
def policy(tiny_net: PolicyNet) -> DrivingPolicy:
    return DrivingPolicy(tiny_net, PROFILES["sim"])


def _frame(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (160, 320, 3), np.uint8)


def test_instruction_selects_its_row(policy: DrivingPolicy) -> None:
    frame = _frame()
    for command in Command:
        out = policy.act(frame, command)
        assert out.command is command
        assert (out.steering, out.throttle) == out.values[command.row]
    assert -1 <= out.steering <= 1 and 0 <= out.throttle <= 1
    assert abs(sum(out.probs) - 1) < 1e-5


def test_argmax_without_instruction(policy: DrivingPolicy) -> None:
    out = policy.act(_frame())
    assert out.command.row == int(np.argmax(out.probs))
    assert (out.steering, out.throttle) == out.values[out.command.row]


def test_sampling_is_seeded(tiny_net: PolicyNet) -> None:
    def run(seed: int) -> list[Command]:
        p = DrivingPolicy(tiny_net, PROFILES["sim"], choose="sample", seed=seed)
        return [p.act(_frame(i % 3)).command for i in range(30)]

    assert run(7) == run(7)
    assert len(set(run(7))) > 1  # the tiny net's p is not one-hot: sampling varies


def test_mirrored_it_steers_alike_either_way_round(tiny_net: PolicyNet) -> None:
    plain = DrivingPolicy(tiny_net, PROFILES["sim"])
    mirrored = DrivingPolicy(tiny_net, PROFILES["sim"], mirror="average")
    frame = _frame()
    seen, mirror_seen = mirrored.act(frame), mirrored.act(np.ascontiguousarray(frame[:, ::-1]))
    for row, mirror_row in ((0, 2), (1, 1), (2, 0)):  # LEFT seen is RIGHT in the mirror
        steering, throttle = seen.values[row]
        assert np.allclose(
            (steering, throttle),
            (-mirror_seen.values[mirror_row][0], mirror_seen.values[mirror_row][1]),
            atol=1e-6,
        )
        assert np.isclose(seen.probs[row], mirror_seen.probs[mirror_row], atol=1e-6)
    assert abs(sum(seen.probs) - 1) < 1e-5
    unmirrored, its_mirror = plain.act(frame), plain.act(np.ascontiguousarray(frame[:, ::-1]))
    assert not np.isclose(unmirrored.values[0][0], -its_mirror.values[2][0], atol=1e-3), (
        "the tiny net alone is not symmetric, so the test above shows the average at work"
    )


def test_checkpoint_profile_is_applied(tmp_path: Path, tiny_net: PolicyNet) -> None:
    path = tmp_path / "m.pt"
    save_checkpoint(path, Checkpoint(TINY, "iphone", tiny_net.state_dict()))
    policy = DrivingPolicy.load(path)
    raw = np.zeros((480, 640, 3), np.uint8)
    out = policy.act(raw, Command.RIGHT)
    assert out.command is Command.RIGHT
    with pytest.raises(ValueError, match="iphone"):
        policy.act(np.zeros((160, 320, 3), np.uint8))


def test_the_default_is_the_generalist_and_takes_phone_frames() -> None:
    from phone_side.car.policy.load import load_policy

    policy = load_policy(None)
    assert policy.profile.name == "iphone"
    out = policy.act(np.full((480, 640, 3), 120, np.uint8), Command.LEFT)
    assert out.command is Command.LEFT and -1.0 <= out.steering <= 1.0


def test_the_cars_settings_choose_the_mirror() -> None:
    from phone_side.car.policy.load import load_car_policy
    from phone_side.car.settings import DriveSettings

    for mirror in ("average", "decision", "off"):
        policy = load_car_policy(DriveSettings(mirror=mirror))
        assert isinstance(policy, DrivingPolicy)
        assert policy.mirror is (mirror == "average")
        assert policy.net.mirror_decision is (mirror == "decision")


def test_a_policy_deciding_from_the_class_token_has_no_decision_to_mirror(
    tiny_net: PolicyNet,
) -> None:
    plain = DrivingPolicy(tiny_net, PROFILES["sim"]).act(_frame()).values
    decision = DrivingPolicy(copy.deepcopy(tiny_net), PROFILES["sim"], mirror="decision")
    assert decision.net.mirror_decision and decision.act(_frame()).values == plain


def test_the_shipped_sim_policy_takes_the_simulators_renders() -> None:
    from phone_side.car.policy.files import DEFAULT_MODEL_PATH
    from phone_side.car.policy.load import load_policy

    policy = load_policy(DEFAULT_MODEL_PATH.with_name("sim.pt"))
    assert policy.profile.name == "sim"
    out = policy.act(np.full((160, 320, 3), 120, np.uint8), Command.RIGHT)
    assert out.command is Command.RIGHT and -1.0 <= out.steering <= 1.0


def test_missing_default_is_a_clear_error(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import phone_side.car.policy.load as load

    monkeypatch.setattr(load, "DEFAULT_MODEL_PATH", tmp_path / "generalist.pt")
    with pytest.raises(CheckpointError, match="codriver-car train"):
        load.load_policy(None)
