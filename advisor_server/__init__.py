"""The codriver advisor server: frames in over zenoh, a VLM (or a stand-in) judges them,
timestamped instructions out; an HTTP API, metrics and a live dashboard beside.

    from advisor_server import AdvisorServer, ServerConfig
    with AdvisorServer(ServerConfig(backend="vision")) as server:
        ...
"""

from advisor_server.backends import Advice, AdviceRequest, Backend, BackendError
from advisor_server.config import OpenAIOptions, ServerConfig
from advisor_server.parser import ParsedAnswer, parse_answer
from advisor_server.service import AdvisorServer

__all__ = [
    "Advice",
    "AdviceRequest",
    "AdvisorServer",
    "Backend",
    "BackendError",
    "OpenAIOptions",
    "ParsedAnswer",
    "ServerConfig",
    "parse_answer",
]
