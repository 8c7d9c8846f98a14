"""New output folders only, written under a temporary name and renamed at the end, so a failed
export or import never overwrites anything and leaves nothing that looks done."""

from __future__ import annotations

import shutil
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from phone_side.lab.lerobot.layout import LeRobotFormatError


def refuse_existing(out: Path) -> None:
    """Never write into (or over) a folder that is there already."""
    if out.exists():
        raise LeRobotFormatError(f"output folder already exists: {out} (not overwriting)")


@contextmanager
def staging(out: Path) -> Iterator[Path]:
    """A sibling folder to write into, renamed to `out` only when everything is written."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        yield tmp
        refuse_existing(out)
        tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
