from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from phone_side.car.policy.checkpoint import Checkpoint, save_checkpoint
from phone_side.car.policy.model import PolicyNet
from phone_side.cli import main
from phone_side.lab.training.export import ExportFormat, export_policy
from tests.policy_fixtures import TINY


@pytest.fixture
def model_path(tmp_path: Path, tiny_net: PolicyNet) -> Path:
    path = tmp_path / "m.pt"
    save_checkpoint(path, Checkpoint(TINY, "sim", tiny_net.state_dict()))
    return path


def test_torchscript_parity(model_path: Path) -> None:
    path, diff = export_policy(model_path, "torchscript")
    assert path.suffix == ".ts" and path.is_file() and diff <= 1e-4
    sidecar = json.loads(path.with_name(path.name + ".json").read_text())
    assert sidecar["camera_profile"] == "sim" and sidecar["input"]["dtype"] == "uint8"


def test_onnx_parity(model_path: Path) -> None:
    pytest.importorskip("onnxruntime")
    path, diff = export_policy(model_path, "onnx")
    assert path.suffix == ".onnx" and path.is_file() and diff <= 1e-4


def _layout_policy(tmp_path: Path) -> Path:
    torch.manual_seed(0)
    cfg = replace(TINY, image_hw=(160, 320), decide_from="layout")  # the sim profile's frames
    net = PolicyNet(cfg)
    for head in (net.action_head, net.class_head):
        torch.nn.init.normal_(head.weight, std=0.5)
    save_checkpoint(tmp_path / "l.pt", Checkpoint(cfg, "sim", net.state_dict()))
    return tmp_path / "l.pt"


@pytest.mark.parametrize("fmt", ["torchscript", "onnx"])
@pytest.mark.parametrize("mirror_decision", [False, True])
def test_a_policy_deciding_from_the_layout_exports(
    tmp_path: Path, fmt: ExportFormat, mirror_decision: bool
) -> None:
    if fmt == "onnx":
        pytest.importorskip("onnxruntime")
    path, diff = export_policy(_layout_policy(tmp_path), fmt, mirror_decision=mirror_decision)
    assert diff <= 1e-4
    sidecar = json.loads(path.with_name(path.name + ".json").read_text())
    assert sidecar["decision"] == ("mirrored" if mirror_decision else "plain")


def test_the_default_export_drives_with_the_cars_default_settings(tmp_path: Path) -> None:
    pytest.importorskip("onnxruntime")
    from phone_side.car.policy.load import load_car_policy
    from phone_side.car.settings import DriveSettings

    out = tmp_path / "default.onnx"
    assert (
        main(["export", str(_layout_policy(tmp_path)), "--format", "onnx", "--out", str(out)]) == 0
    )
    load_car_policy(DriveSettings(policy=str(out)))  # refuses a file of another decision


def test_cli_prints_parity(model_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = model_path.with_name("cli.ts")
    assert main(["export", str(model_path), "--format", "torchscript", "--out", str(out)]) == 0
    assert "parity max abs diff" in capsys.readouterr().out and out.is_file()
