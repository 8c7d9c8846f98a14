"""Export a policy checkpoint to TorchScript or ONNX, and check the copy against PyTorch.

The exported graph is `ExportedPolicy`: input `image` (B, 160, 320, 3) uint8 RGB already through
the checkpoint's camera profile; outputs `V` (B, 3, 2) and `p` (B, 3). Batch size is dynamic.
With `mirror_decision` the graph decides on the layout and its mirror (the car's --mirror
decision), and the ONNX file's metadata says so, for the car to check against its setting.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from phone_side.car.camera_profiles import get_profile
from phone_side.car.policy.checkpoint import load_checkpoint
from phone_side.car.policy.model import ExportedPolicy, PolicyNet
from phone_side.car.policy.onnx_inference import (
    DECISION_KEY,
    PROFILE_KEY,
    ROWS,
    ROWS_KEY,
    OnnxPolicy,
)
from phone_side.car.settings import DriveSettings, Mirror

ExportFormat = Literal["torchscript", "onnx"]
_SUFFIX = {"torchscript": ".ts", "onnx": ".onnx"}


def _probe_images(h: int, w: int, n: int = 4, seed: int = 0) -> torch.Tensor:
    """(n, h, w, 3) uint8 random frames for tracing and the parity check."""
    return torch.from_numpy(np.random.default_rng(seed).integers(0, 256, (n, h, w, 3), np.uint8))


def _decision(net: PolicyNet) -> str:
    """What the graph's decision is, for the car to check against its --mirror: "mirrored" or
    "plain" from the layout, or "class-token" (nothing to mirror, fit for any setting)."""
    if net.layout_head is None:
        return "class-token"
    return "mirrored" if net.mirror_decision else "plain"


def _run_exported(
    path: Path, fmt: ExportFormat, images: torch.Tensor, decision: str
) -> list[np.ndarray]:
    if fmt == "torchscript":
        module = torch.jit.load(str(path))
        with torch.inference_mode():
            return [t.numpy() for t in module(images)]
    # Opened as the car opens it, so the check covers the metadata too.
    mirror: Mirror = "decision" if decision == "mirrored" else "off"
    session = OnnxPolicy.load(path, mirror=mirror).session
    return list(session.run(["V", "p"], {"image": images.numpy()}))


def _write(
    wrapper: ExportedPolicy,
    example: torch.Tensor,
    fmt: ExportFormat,
    path: Path,
    meta: dict[str, str],
) -> None:
    if fmt == "torchscript":
        with torch.no_grad():
            torch.jit.trace(wrapper, example).save(str(path))
        return
    torch.onnx.export(
        wrapper,
        (example,),
        str(path),
        input_names=["image"],
        output_names=["V", "p"],
        dynamic_axes={"image": {0: "batch"}, "V": {0: "batch"}, "p": {0: "batch"}},
        opset_version=17,
        dynamo=False,  # the torch.export-based exporter needs onnxscript, not a dependency here
    )
    _write_metadata(path, meta)


def _write_metadata(path: Path, meta: dict[str, str]) -> None:
    """Write the camera profile, the rows of V and the decision into the ONNX file's metadata,
    so the car's OnnxPolicy needs nothing but the file."""
    import onnx

    model = onnx.load(str(path))
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, str(path))


def export_policy(
    model_path: str | Path,
    fmt: ExportFormat,
    out: str | Path | None = None,
    *,
    mirror_decision: bool | None = None,
) -> tuple[Path, float]:
    """Write the exported model (default: MODEL with .ts/.onnx) and a .json sidecar (profile,
    input layout, decision), the decision mirrored as the car drives by default unless
    `mirror_decision` says; returns (path, max abs difference of V and p against PyTorch)."""
    if fmt not in _SUFFIX:
        raise ValueError(f"format must be torchscript or onnx, got {fmt!r}")
    ckpt = load_checkpoint(model_path)
    net = ckpt.build()
    net.mirror_decision = (
        DriveSettings().mirror == "decision" if mirror_decision is None else mirror_decision
    )
    decision = _decision(net)
    wrapper = ExportedPolicy(net).train(False)
    # Traced at the size the camera profile gives, which is what either runtime is fed.
    profile = get_profile(ckpt.camera_profile)
    h, w = profile.out_height, profile.out_width
    images = _probe_images(h, w)
    out_path = Path(out) if out is not None else Path(model_path).with_suffix(_SUFFIX[fmt])
    with torch.inference_mode():
        expected = [t.numpy() for t in wrapper(images)]
    with warnings.catch_warnings():
        # The graph is traced for the configured input size, so the size check in ViT.forward
        # becoming a constant is intended; TorchScript and the TorchScript-based ONNX exporter
        # warn that they are deprecated upstream (see docs/policy.md).
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.simplefilter("ignore", DeprecationWarning)
        meta = {PROFILE_KEY: ckpt.camera_profile, ROWS_KEY: ROWS, DECISION_KEY: decision}
        _write(wrapper, images[:1], fmt, out_path, meta)
    got = _run_exported(out_path, fmt, images, decision)
    max_abs_diff = max(float(np.abs(a - b).max()) for a, b in zip(expected, got, strict=True))
    sidecar = {
        "source_checkpoint": str(model_path),
        "format": fmt,
        "camera_profile": ckpt.camera_profile,
        "input": {"name": "image", "shape": ["batch", h, w, 3], "dtype": "uint8", "layout": "RGB"},
        "outputs": {"V": ["batch", 3, 2], "p": ["batch", 3]},
        "rows": ["LEFT", "MIDDLE", "RIGHT"],
        "decision": decision,
        "parity_max_abs_diff": max_abs_diff,
    }
    out_path.with_name(out_path.name + ".json").write_text(json.dumps(sidecar, indent=2) + "\n")
    return out_path, max_abs_diff
