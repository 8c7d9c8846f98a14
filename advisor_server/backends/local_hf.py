"""A local Hugging Face image-text-to-text model (LLaVA-style, Qwen-VL-style) from a directory.

`transformers` is an optional dependency (`pip install -e '.[transformers]'`), imported only
when this backend starts. Loading never touches the network (`local_files_only`). One worker
thread: generate() on one model is not made for concurrent calls.
"""

from __future__ import annotations

import asyncio
import re
from pathlib import Path
from typing import Any

import numpy as np

from advisor_server.backends.base import Advice, AdviceRequest, BackendError, WorkerThreads
from advisor_server.parser import parse_answer
from shared import ConfigError


def missing_for_model(model_dir: Path, err: ImportError) -> str:
    """One line naming the package a model's code needs and this install lacks."""
    found = re.search(r"requires the (\w+) library", str(err), re.IGNORECASE)
    package = (found.group(1).lower() if found else None) or err.name or "a package"
    return (
        f"the model in {model_dir} needs {package}, which is not installed here; install the "
        f"{package} build that matches your torch (docs/advisor.md, the transformers backend)"
    )


class TransformersBackend:
    name = "transformers"

    def __init__(self, model_dir: Path, max_new_tokens: int = 512) -> None:
        self.model_dir = model_dir
        self.model = model_dir.name
        self.max_new_tokens = max_new_tokens
        self._threads = WorkerThreads(1, "hf-generate")
        self._model: Any = None
        self._processor: Any = None
        self._device = "cpu"

    async def start(self) -> None:
        await self._threads.run(self._load)

    def _load(self) -> None:
        try:
            import torch
            import transformers
        except ImportError as err:
            raise ConfigError(
                "--backend transformers needs the optional dependency: "
                "pip install -e '.[transformers]'"
            ) from err
        if not self.model_dir.is_dir():
            raise ConfigError(f"--model-dir {self.model_dir} is not a directory")
        self._device = "cuda" if torch.cuda.is_available() else "cpu"
        dtype = torch.float16 if self._device == "cuda" else torch.float32
        try:
            processors: Any = transformers.AutoProcessor  # from_pretrained is unannotated
            self._processor = processors.from_pretrained(self.model_dir, local_files_only=True)
            model: Any = transformers.AutoModelForImageTextToText.from_pretrained(
                self.model_dir, local_files_only=True, dtype=dtype
            )  # Any: transformers' annotation of .to() names the model as its argument
            self._model = model.to(self._device)
        except (OSError, ValueError) as err:
            raise ConfigError(f"cannot load a model from {self.model_dir}: {err}") from err
        except ImportError as err:  # e.g. Qwen-VL's image processor without torchvision
            raise ConfigError(missing_for_model(self.model_dir, err)) from err
        self._model.train(False)

    async def advise(self, request: AdviceRequest) -> Advice:
        text = await self._threads.run(lambda: self._generate(request.prompt, request.rgb))
        parsed = parse_answer(text)
        return Advice(parsed.command, text, reason=parsed.reason)

    def _generate(self, prompt: str, rgb: np.ndarray) -> str:
        import torch
        from PIL import Image

        if self._model is None:
            raise BackendError("not_loaded", "the model is not loaded")
        messages = [
            {"role": "user", "content": [{"type": "text", "text": prompt}, {"type": "image"}]}
        ]
        chat = self._processor.apply_chat_template(messages, add_generation_prompt=True)
        inputs = self._processor(images=Image.fromarray(rgb), text=chat, return_tensors="pt")
        inputs = inputs.to(self._device)
        with torch.inference_mode():
            output = self._model.generate(
                **inputs, max_new_tokens=self.max_new_tokens, do_sample=False
            )
        new_tokens = output[0, inputs["input_ids"].shape[1] :]
        return str(self._processor.decode(new_tokens, skip_special_tokens=True))

    async def ready(self) -> bool:
        return self._model is not None

    async def close(self) -> None:
        await asyncio.to_thread(self._threads.close)
