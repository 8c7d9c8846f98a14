"""codriver's wire contract: messages, codec, the frames' JPEG codec, key expressions, commands,
zenoh sessions, clocks, and the way both sides declare their settings.

Both sides import only what is listed here; `tests/shared/test_public_api.py` checks that.
"""

from shared.clock import Clock, ManualClock, MonotonicClock
from shared.codec import MAX_MESSAGE_BYTES, decode, decode_as, encode
from shared.commands import Command
from shared.errors import CodriverError, ConfigError, ProtocolError
from shared.extras import missing_extra, missing_for
from shared.jpeg import InvalidImage, decode_jpeg, encode_jpeg
from shared.keys import DEFAULT_PREFIX, Keys, is_valid_id
from shared.messages import (
    MAX_DIMENSION_PX,
    MAX_IMAGE_BYTES,
    MAX_REASONING_CHARS,
    SCHEMA_VERSION,
    Control,
    ControlAction,
    Frame,
    Instruction,
    Message,
    Mode,
    Telemetry,
    next_decision_problem,
)
from shared.session import (
    SessionConfig,
    TlsFiles,
    add_session_args,
    exposed_endpoints,
    has_subscribers,
    is_loopback_host,
    open_session,
    session_config_from_args,
    undeclare,
    warn_if_exposed,
)
from shared.settings import (
    add_setting_args,
    declared,
    given_settings,
    setting,
    settings_from_mapping,
    settings_table,
)

__all__ = [
    "DEFAULT_PREFIX",
    "MAX_DIMENSION_PX",
    "MAX_IMAGE_BYTES",
    "MAX_MESSAGE_BYTES",
    "MAX_REASONING_CHARS",
    "SCHEMA_VERSION",
    "Clock",
    "CodriverError",
    "Command",
    "ConfigError",
    "Control",
    "ControlAction",
    "Frame",
    "Instruction",
    "InvalidImage",
    "Keys",
    "ManualClock",
    "Message",
    "Mode",
    "MonotonicClock",
    "ProtocolError",
    "SessionConfig",
    "Telemetry",
    "TlsFiles",
    "add_session_args",
    "add_setting_args",
    "declared",
    "decode",
    "decode_as",
    "decode_jpeg",
    "encode",
    "encode_jpeg",
    "exposed_endpoints",
    "given_settings",
    "has_subscribers",
    "is_loopback_host",
    "is_valid_id",
    "missing_extra",
    "missing_for",
    "next_decision_problem",
    "open_session",
    "session_config_from_args",
    "setting",
    "settings_from_mapping",
    "settings_table",
    "undeclare",
    "warn_if_exposed",
]
