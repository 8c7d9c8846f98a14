"""Replicas on one prefix split the cars among themselves, with no coordinator.

Every advisor holds the liveliness token `<prefix>/@advisor/<server_id>` while it answers, and
watches everyone's: so each knows the live set. A car belongs to the live advisor with the
highest rendezvous score, hash(advisor, vehicle): all replicas agree without a word, and an
advisor that joins or leaves moves only the cars it gains or loses (about 1/N of them). A
replica killed outright loses its token when zenoh sees its link close, and the others take
its cars from the next frame on.
"""

from __future__ import annotations

import hashlib
import logging
import threading
from collections.abc import Iterable

import zenoh

from shared import Keys

log = logging.getLogger(__name__)


def score(server_id: str, vehicle: str) -> int:
    """The rendezvous weight of `vehicle` on `server_id`: stable across processes and runs."""
    digest = hashlib.blake2b(f"{server_id}\0{vehicle}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big")


def owner_of(vehicle: str, live: Iterable[str]) -> str:
    """The live advisor that answers `vehicle` (ties, all but impossible, go by id)."""
    return max(live, key=lambda server_id: (score(server_id, vehicle), server_id))


class Fleet:
    """This replica's view of the live advisors; `owns` is asked from zenoh's threads."""

    def __init__(self, keys: Keys, server_id: str) -> None:
        self.keys = keys
        self.server_id = server_id
        self._lock = threading.Lock()
        self._live = frozenset({server_id})  # itself from the start: it answers as it joins

    @property
    def live(self) -> list[str]:
        return sorted(self._live)

    def owns(self, vehicle: str) -> bool:
        return owner_of(vehicle, self._live) == self.server_id

    def watch(self, session: zenoh.Session) -> zenoh.Subscriber[None]:
        """Follow the advisors' tokens, those already declared included (history)."""
        return session.liveliness().declare_subscriber(
            self.keys.all_advisors(), self.on_token, history=True
        )

    def on_token(self, sample: zenoh.Sample) -> None:
        server_id = str(sample.key_expr).rpartition("/")[2]
        if server_id == self.server_id:  # its own token: it is live while it runs
            return
        joined = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            before = self._live
            self._live = before | {server_id} if joined else before - {server_id}
            changed, count = self._live != before, len(self._live)
        if changed:
            verb = "joined" if joined else "left"
            log.info("advisor %s %s: %d live on %s", server_id, verb, count, self.keys.prefix)
