"""Log records leave the control loop through a queue, so a slow terminal or disk never
delays a tick: the loop's log calls only enqueue, a listener thread does the writing."""

from __future__ import annotations

import contextlib
import logging
import logging.handlers
import queue
from collections.abc import Iterator


@contextlib.contextmanager
def queued_logging() -> Iterator[None]:
    """Move the root logger's handlers behind a queue for the duration of the block."""
    root = logging.getLogger()
    handlers = root.handlers[:]
    records: queue.SimpleQueue[logging.LogRecord] = queue.SimpleQueue()
    listener = logging.handlers.QueueListener(records, *handlers, respect_handler_level=True)
    root.handlers = [logging.handlers.QueueHandler(records)]
    listener.start()
    try:
        yield
    finally:
        listener.stop()
        root.handlers = handlers
