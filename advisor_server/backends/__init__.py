"""Backends behind one interface (`Backend`); `make_backend` picks one from the config.

Heavy or optional imports (OpenCV analysis, the openai SDK, transformers) happen only for the
backend chosen.
"""

from __future__ import annotations

from advisor_server.backends.base import Advice, AdviceRequest, Backend, BackendError
from advisor_server.config import ServerConfig

__all__ = ["Advice", "AdviceRequest", "Backend", "BackendError", "make_backend"]


def make_backend(config: ServerConfig) -> Backend:
    backend = _backend(config)
    if config.answer_delay_s > 0:
        from advisor_server.backends.delayed import DelayedBackend

        return DelayedBackend(backend, config.answer_delay_s)
    return backend


def _backend(config: ServerConfig) -> Backend:
    if config.backend == "oracle":
        from advisor_server.backends.oracle import OracleBackend

        return OracleBackend()
    if config.backend == "vision":
        from advisor_server.backends.vision import VisionBackend

        return VisionBackend(workers=min(config.max_concurrency, 4))
    if config.backend == "openai":
        from advisor_server.backends.openai_chat import OpenAIBackend

        return OpenAIBackend(config.openai, config.timeout_s)
    if config.backend == "transformers" and config.model_dir is not None:
        from advisor_server.backends.local_hf import TransformersBackend

        return TransformersBackend(config.model_dir, config.openai.max_tokens)
    raise AssertionError(f"unreachable: backend {config.backend!r} passed validation")
