"""Where the shipped policy lives and how a bad policy file is reported, with no runtime
imported: a car that runs ONNX has no torch."""

from __future__ import annotations

from pathlib import Path

from shared import CodriverError

DEFAULT_MODEL_PATH = Path(__file__).resolve().parent.parent / "models" / "generalist.pt"


class CheckpointError(CodriverError):
    """A policy file (checkpoint or export) is missing, corrupt, or does not fit the model;
    the message names the file."""
