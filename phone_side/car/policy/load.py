"""Which runtime drives: a `.onnx` export runs on ONNX Runtime (no torch needed), anything else
is a checkpoint for PyTorch. Each runtime is imported only when its kind of file is loaded."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import TYPE_CHECKING

from phone_side.car.policy.files import DEFAULT_MODEL_PATH, CheckpointError
from phone_side.car.policy.output import ChooseRule
from phone_side.car.settings import DriveSettings, Mirror

if TYPE_CHECKING:
    from phone_side.car.policy.inference import DrivingPolicy
    from phone_side.car.policy.onnx_inference import OnnxPolicy


def load_policy(
    path: str | Path | None,
    *,
    threads: int = 1,
    choose: ChooseRule = "argmax",
    seed: int | None = None,
    mirror: Mirror | None = None,
) -> DrivingPolicy | OnnxPolicy:
    """The policy at `path` (None: the shipped default) on `threads` CPU threads, mirrored as
    `mirror` says (DriveSettings.mirror); None: the file as it is, a checkpoint in one pass and
    an export as it was exported. For a checkpoint the threads are torch's process-wide count,
    set here on purpose: this is the call that readies the process to drive."""
    path = Path(path) if path is not None else DEFAULT_MODEL_PATH
    if path == DEFAULT_MODEL_PATH and not path.is_file():
        raise CheckpointError(
            f"the default policy {path} is missing; train one with `codriver-car train` "
            "(see docs/policy.md) or pass a model path"
        )
    if path.suffix == ".onnx":
        _require("onnxruntime", f"{path} is an ONNX export", "car-onnx")
        from phone_side.car.policy.onnx_inference import OnnxPolicy

        return OnnxPolicy.load(path, threads=threads, choose=choose, seed=seed, mirror=mirror)
    _require("torch", f"{path} is a PyTorch checkpoint", "car")
    from phone_side.car.policy.inference import DrivingPolicy, set_torch_threads

    set_torch_threads(threads)
    return DrivingPolicy.load(path, choose=choose, seed=seed, mirror=mirror or "off")


def load_car_policy(settings: DriveSettings) -> DrivingPolicy | OnnxPolicy:
    """The policy a car drives with `settings`: its file, threads and --mirror."""
    return load_policy(settings.policy, threads=settings.threads, mirror=settings.mirror)


def _require(module: str, what: str, extra: str) -> None:
    if importlib.util.find_spec(module) is None:
        raise CheckpointError(
            f"{what}, and {module} is not installed: pip install -e '.[{extra}]', or "
            "drive an export that fits this install (docs/car.md, a car without torch)"
        )
