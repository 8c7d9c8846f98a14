"""The policy on ONNX Runtime: the same actions as on PyTorch, the same camera profile, and a
clear error for a file that is not a codriver export."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import get_args

import numpy as np
import pytest
import torch

from phone_side.car.control_loop import ControlLoop
from phone_side.car.policy.checkpoint import Checkpoint, save_checkpoint
from phone_side.car.policy.files import CheckpointError
from phone_side.car.policy.inference import DrivingPolicy
from phone_side.car.policy.load import load_policy
from phone_side.car.policy.model import PolicyNet
from phone_side.car.policy.onnx_inference import DECISION_KEY, OnnxPolicy
from phone_side.car.policy.vit import ViTConfig
from phone_side.car.settings import DriveSettings, Mirror
from phone_side.lab.training.export import export_policy
from shared import Command, ManualClock, Mode
from tests.car.helpers import VEHICLE, FakeCamera, RecordingActuator

pytest.importorskip("onnxruntime")

# The exported graph is traced at the policy's input size, 160x320, as the profiles give it.
SMALL = ViTConfig(dim=32, depth=1, heads=2, patch=16, image_hw=(160, 320))


def _export(
    tmp_path: Path, profile: str, downsample: int = 1, decide_from: str = "token"
) -> tuple[Path, Path]:
    torch.manual_seed(0)
    config = replace(SMALL, downsample=downsample, decide_from=decide_from)
    net = PolicyNet(config)
    for head in (net.action_head, net.class_head):
        torch.nn.init.normal_(head.weight, std=0.5)
    checkpoint = tmp_path / f"{profile}.pt"
    save_checkpoint(checkpoint, Checkpoint(config, profile, net.state_dict()))
    exported, diff = export_policy(checkpoint, "onnx", mirror_decision=decide_from == "layout")
    assert diff <= 1e-4
    return checkpoint, exported


def _frames(hw: tuple[int, int], n: int = 4) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (*hw, 3), np.uint8) for _ in range(n)]


@pytest.mark.parametrize(
    ("profile", "camera_hw", "downsample"), [("sim", (160, 320), 1), ("iphone", (480, 640), 2)]
)
def test_same_actions_as_pytorch(
    tmp_path: Path, profile: str, camera_hw: tuple[int, int], downsample: int
) -> None:
    checkpoint, exported = _export(tmp_path, profile, downsample)
    onnx_policy = load_policy(exported)
    assert isinstance(onnx_policy, OnnxPolicy) and onnx_policy.profile.name == profile
    for mirror in ("off", "average"):  # judged once, or averaged with the mirror image
        _assert_same_actions(checkpoint, exported, mirror, camera_hw)
    with pytest.raises(ValueError, match=profile):  # a frame the camera profile refuses
        load_policy(exported).act(np.zeros((100, 100, 3), np.uint8))


def _assert_same_actions(
    checkpoint: Path, exported: Path, mirror: Mirror, camera_hw: tuple[int, int]
) -> None:
    torch_policy = DrivingPolicy.load(checkpoint, mirror=mirror)
    onnx_policy = load_policy(exported, mirror=mirror)
    for frame in _frames(camera_hw):
        for instruction in (None, *Command):
            a, b = torch_policy.act(frame, instruction), onnx_policy.act(frame, instruction)
            assert a.command is b.command
            assert np.allclose(a.values, b.values, atol=1e-4)
            assert np.allclose(a.probs, b.probs, atol=1e-4)


def test_the_mirrored_decision_is_in_the_graph_and_named(tmp_path: Path) -> None:
    checkpoint, exported = _export(tmp_path, "sim", decide_from="layout")
    _assert_same_actions(checkpoint, exported, "decision", (160, 320))
    for mirror in ("off", "average"):  # another decision than the file's is asked for
        with pytest.raises(CheckpointError, match=r"mirrored decision.*drive it with --mirror "
                           r"decision, or export it again .*--mirror off`"):  # fmt: skip
            load_policy(exported, mirror=mirror)
    plain = tmp_path / "plain.onnx"
    export_policy(checkpoint, "onnx", plain, mirror_decision=False)
    with pytest.raises(CheckpointError, match=r"plain decision.*--mirror off \(or average\)"):
        load_policy(plain, mirror="decision")
    for as_exported in (exported, plain):  # no setting: the file as it is
        assert load_policy(as_exported).mirror is False
    _, class_token = _export(tmp_path, "iphone")  # no layout: fit for any setting
    for any_mirror in get_args(Mirror):
        load_policy(class_token, mirror=any_mirror)


def test_an_export_from_before_the_decision_key_is_named_under_the_mirrored_decision(
    tmp_path: Path,
) -> None:
    import onnx

    _, exported = _export(tmp_path, "sim")
    old = onnx.load(str(exported))
    kept = [e for e in old.metadata_props if e.key != DECISION_KEY]
    del old.metadata_props[:]
    old.metadata_props.extend(kept)
    before = tmp_path / "before.onnx"
    onnx.save(old, str(before))
    with pytest.raises(CheckpointError, match="before exports named their decision"):
        load_policy(before, mirror="decision")
    load_policy(before, mirror="off")  # plain, as every export was then


def test_the_control_loop_drives_on_it(tmp_path: Path) -> None:
    _, exported = _export(tmp_path, "sim")
    clock = ManualClock(1_000_000_000)
    camera, actuator = FakeCamera(clock, (160, 320)), RecordingActuator()
    loop = ControlLoop(
        DriveSettings(), vehicle=VEHICLE, camera=camera, actuator=actuator,
        policy=load_policy(exported), clock=clock,
    )  # fmt: skip
    for _ in range(3):
        camera.capture()
        report = loop.tick()
        clock.advance_s(1 / 30)
    assert report.decision.mode is Mode.FALLBACK and report.times.policy_ns > 0
    assert len(actuator.applied) == 3


def test_files_that_are_not_an_export_are_named(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="not found"):
        load_policy(tmp_path / "missing.onnx")
    corrupt = tmp_path / "corrupt.onnx"
    corrupt.write_bytes(b"not a model")
    with pytest.raises(CheckpointError, match="corrupt ONNX policy"):
        load_policy(corrupt)
    _, exported = _export(tmp_path, "sim")
    import onnx

    bare = onnx.load(str(exported))
    del bare.metadata_props[:]
    unnamed = tmp_path / "unnamed.onnx"
    onnx.save(bare, str(unnamed))
    with pytest.raises(CheckpointError, match="names no camera profile"):
        load_policy(unnamed)
