"""Which extra of the codriver distribution brings a package, so that a command a user's
install cannot run says, in one line, what to install (tests/deploy/test_extras.py checks this
table against pyproject.toml)."""

from __future__ import annotations

# Import name -> the extra that brings it.
EXTRA_OF = {
    "torch": "car",
    "serial": "car",
    "onnxruntime": "car-onnx",
    "fastapi": "server",
    "uvicorn": "server",
    "openai": "server",
    "transformers": "transformers",
    "pybullet": "lab",
    "gymnasium": "lab",
    "matplotlib": "lab",
    "PIL": "lab",
    "tqdm": "lab",
    "onnx": "lab",
}


def missing_extra(err: ModuleNotFoundError) -> str | None:
    """One line naming the extra to install for a missing package of ours, else None."""
    module = (err.name or "").split(".")[0]
    extra = EXTRA_OF.get(module)
    if extra is None:
        return None
    return f"{module} is not installed here; it comes with pip install 'codriver[{extra}]'"
