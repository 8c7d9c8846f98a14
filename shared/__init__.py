"""codriver's wire contract: messages, codec, key expressions, commands, zenoh sessions, clocks."""

from shared.commands import Command

__all__ = ["Command"]
