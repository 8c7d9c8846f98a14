"""The policy on ONNX Runtime, for a car without torch: an exported `.onnx` file (`codriver-car
export MODEL --format onnx`) with the same camera profile and outputs as its checkpoint.

The export takes (B, H, W, 3) uint8 frames already through the camera profile as `image` and
gives `V` (B, 3, 2) and `p` (B, 3); its metadata names the profile (`codriver.camera_profile`)
and whether the decision in the graph is mirrored (`codriver.decision`; `--mirror decision`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from phone_side.car.camera_profiles import CameraProfile, get_profile
from phone_side.car.policy.files import CheckpointError
from phone_side.car.policy.output import Chooser, ChooseRule, PolicyOutput, heads
from phone_side.car.settings import Mirror
from shared import Command

PROFILE_KEY = "codriver.camera_profile"
ROWS_KEY = "codriver.rows"
ROWS = "LEFT,MIDDLE,RIGHT"
# What the graph decides from: "mirrored" or "plain" layout, or "class-token" (nothing to mirror)
DECISION_KEY = "codriver.decision"
DECISIONS = ("mirrored", "plain", "class-token")


class OnnxPolicy:
    """An exported policy on ONNX Runtime's CPU provider; `threads` are this session's own."""

    def __init__(
        self,
        session: Any,  # onnxruntime.InferenceSession
        profile: CameraProfile,
        *,
        choose: ChooseRule = "argmax",
        seed: int | None = None,
        mirror: bool = False,
    ) -> None:
        self.session = session
        self.profile = profile
        self.chooser = Chooser(choose, seed)
        self.mirror = mirror  # average each frame with its mirror image (output.heads)

    @classmethod
    def load(
        cls,
        path: str | Path,
        *,
        threads: int = 1,
        choose: ChooseRule = "argmax",
        seed: int | None = None,
        mirror: Mirror | None = None,
    ) -> OnnxPolicy:
        """Open an export; CheckpointError naming the file if it is missing, corrupt, not a
        codriver policy, or exported with another decision than `mirror` asks for (None: run
        the file as it was exported)."""
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"policy file not found: {path}")
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        try:
            session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as err:  # onnxruntime raises its own types for a damaged file
            raise CheckpointError(f"corrupt ONNX policy {path}: {err}") from None
        meta = session.get_modelmeta().custom_metadata_map
        if PROFILE_KEY not in meta:
            raise CheckpointError(
                f"{path} names no camera profile ({PROFILE_KEY}); export it with "
                "`codriver-car export MODEL --format onnx`"
            )
        if meta.get(ROWS_KEY, ROWS) != ROWS:
            raise CheckpointError(f"{path}: rows {meta[ROWS_KEY]!r}, expected {ROWS}")
        inputs = [(i.name, i.type) for i in session.get_inputs()]
        outputs = [o.name for o in session.get_outputs()]
        if inputs != [("image", "tensor(uint8)")] or outputs != ["V", "p"]:
            raise CheckpointError(f"{path}: inputs {inputs} and outputs {outputs} are not a policy")
        try:
            profile = get_profile(meta[PROFILE_KEY])
        except ValueError as err:
            raise CheckpointError(f"{path}: {err}") from None
        shape = list(session.get_inputs()[0].shape)[1:]
        if shape != [profile.out_height, profile.out_width, 3]:
            raise CheckpointError(
                f"{path} takes {shape} images, but profile {profile.name} gives "
                f"{[profile.out_height, profile.out_width, 3]}"
            )
        if mirror is not None:
            _check_decision(path, meta.get(DECISION_KEY), mirror)
        return cls(session, profile, choose=choose, seed=seed, mirror=mirror == "average")

    def preprocess(self, image_rgb: np.ndarray) -> np.ndarray:
        """Camera frame (H, W, 3) uint8 RGB -> the network's (160, 320, 3) uint8 input."""
        return self.profile.apply(image_rgb)

    def act_preprocessed(
        self, input_rgb: np.ndarray, instruction: Command | None = None
    ) -> PolicyOutput:
        V, p = heads(self._forward, input_rgb, self.mirror)
        return self.chooser.output(V, p, instruction)

    def _forward(self, batch_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        V, p = self.session.run(["V", "p"], {"image": batch_rgb})
        return V, p

    def act(self, image_rgb: np.ndarray, instruction: Command | None = None) -> PolicyOutput:
        return self.act_preprocessed(self.preprocess(image_rgb), instruction)


def _check_decision(path: Path, decision: str | None, mirror: Mirror) -> None:
    """CheckpointError unless the graph's decision is the one --mirror `mirror` drives."""
    export = "`codriver-car export MODEL --format onnx --mirror"
    if decision is None:  # exported before the key: plain, from a layout or the class token
        if mirror == "decision":
            raise CheckpointError(
                f"{path} was exported before exports named their decision; export it again "
                f"({export} decision`), or drive it with --mirror off"
            )
        return
    if decision not in DECISIONS:
        raise CheckpointError(f"{path}: unknown decision {decision!r}, expected one of {DECISIONS}")
    if decision != "class-token" and (decision == "mirrored") != (mirror == "decision"):
        fits = "decision" if decision == "mirrored" else "off (or average)"
        again = "decision" if mirror == "decision" else "off"
        raise CheckpointError(
            f"{path} holds a {decision} decision, and --mirror {mirror} was asked for; drive it "
            f"with --mirror {fits}, or export it again ({export} {again}`)"
        )
