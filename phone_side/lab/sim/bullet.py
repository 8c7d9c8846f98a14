"""PyBullet, imported once with its banner silenced.

Importing pybullet prints `pybullet build time: ...` from C straight to the process's file
descriptors, past Python's `sys.stdout` and `sys.stderr`, into every command's output. The
import here points descriptors 1 and 2 at /dev/null, flushes C's buffers while they still do,
and puts them back; an import error is raised after that, so it is still seen.
"""

from __future__ import annotations

import ctypes
import os
import sys
from typing import Any


def _import_quietly() -> Any:
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        import pybullet

        ctypes.CDLL(None).fflush(None)  # the banner may still sit in C's stdio buffers
    finally:
        for fd, copy in zip((1, 2), saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(null)
    return pybullet


p: Any = _import_quietly()
