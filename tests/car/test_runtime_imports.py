"""The car runtime stands on its own: importing all of it loads nothing of the lab or the server
and none of their packages, and a drive on an ONNX policy does not even load torch."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from phone_side.car.policy.checkpoint import Checkpoint, save_checkpoint
from phone_side.car.policy.model import PolicyNet
from phone_side.car.policy.vit import ViTConfig

THEIRS = ("fastapi", "uvicorn", "openai", "pybullet", "gymnasium", "matplotlib")
NOT_THE_RUNTIME = ("phone_side.lab", "phone_side.cli", "advisor_server")
PRINT_MODULES = "import json, sys; print(json.dumps(sorted(sys.modules)))"


def _modules_after(code: str, *args: str) -> tuple[set[str], str]:
    """The modules loaded by `code` in a fresh interpreter, and what else it printed."""
    done = subprocess.run(
        [sys.executable, "-c", f"{code}\n{PRINT_MODULES}", *args],
        capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    *other, last = done.stdout.strip().splitlines()
    return set(json.loads(last)), "\n".join(other) + done.stderr


def _not_allowed(modules: set[str]) -> set[str]:
    return {
        name for name in modules if name.split(".")[0] in THEIRS or name.startswith(NOT_THE_RUNTIME)
    }


def test_importing_every_module_of_the_runtime_loads_no_lab_server_or_their_packages() -> None:
    code = (
        "import importlib, pkgutil, phone_side.car as car\n"
        "for info in pkgutil.walk_packages(car.__path__, 'phone_side.car.'):\n"
        "    importlib.import_module(info.name)\n"
        "print(len(sys.modules))"
    )
    modules, _ = _modules_after(f"import sys\n{code}")
    assert "phone_side.car.control_loop" in modules and "phone_side.car.policy.load" in modules
    assert not _not_allowed(modules)


def _video(path: Path, frames: int = 90) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (320, 160))
    rng = np.random.default_rng(0)
    for _ in range(frames):
        writer.write(rng.integers(0, 256, (160, 320, 3), np.uint8))
    writer.release()
    return path


def _onnx_policy(tmp_path: Path) -> Path:
    from phone_side.lab.training.export import export_policy

    config = ViTConfig(dim=32, depth=1, heads=2, patch=16, image_hw=(160, 320))
    torch.manual_seed(0)
    checkpoint = tmp_path / "small.pt"
    save_checkpoint(checkpoint, Checkpoint(config, "sim", PolicyNet(config).state_dict()))
    return export_policy(checkpoint, "onnx")[0]


def test_a_drive_on_an_onnx_policy_loads_no_torch(tmp_path: Path) -> None:
    pytest.importorskip("onnxruntime")
    policy, video = _onnx_policy(tmp_path), _video(tmp_path / "camera.avi")
    # `codriver-car drive` as a car runs it, stopped by Ctrl-C after 1.5 s of driving.
    code = (
        "import os, signal, sys, threading\n"
        "from phone_side.cli import main\n"
        "threading.Timer(1.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()\n"
        "print('exit', main(sys.argv[1:]))"
    )
    argv = ["drive", "--platform", "dry-run", "--camera", str(video), "--policy", str(policy),
            "--advisor", "none"]  # fmt: skip
    modules, output = _modules_after(code, *argv)
    # it drove: from the stop of a camera not yet delivering, or at once when it already was
    assert "exit 0" in output and "-> fallback" in output, output
    assert "onnxruntime" in modules
    assert "torch" not in modules and not {m for m in modules if m.split(".")[0] in THEIRS}
