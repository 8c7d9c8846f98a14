"""The oracle's labelled frames kept on disk between runs of the vision bench.

Driving the expert through a split's 40 scenes takes minutes; analysing their frames takes
seconds. So a change to the analysis is measured faster on frames driven once. A drive is found
again only under the same scenario file, seed, sampling, lighting, camera and simulator source
(every `.py` of `phone_side/lab/sim` and `shared`), so a change to any of them drives again
rather than scoring stale frames.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import zipfile
from collections.abc import Iterable
from functools import cache
from pathlib import Path

import numpy as np

import shared
from phone_side.lab.sim.labelled import LabelledFrame, oracle_frames
from phone_side.lab.sim.scenario import scenario_path
from shared import Command

log = logging.getLogger(__name__)

NO_COMMAND = "-"  # then_command where the oracle names no next decision


def labelled_frames(
    cache_dir: Path | None,
    scenario: str,
    seed: int,
    every: int,
    lighting: str | None,
    camera: str,
    every_frame: bool,
) -> Iterable[LabelledFrame]:
    """`oracle_frames(...)`, read from `cache_dir` where it holds this drive, else driven and
    stored there; no cache_dir: driven (and streamed) every time. A damaged file is driven
    again and replaced, with a warning."""
    frames = oracle_frames(scenario, seed, every, lighting, camera=camera, every_frame=every_frame)
    if cache_dir is None:
        return frames
    settings: list[object] = [seed, every, lighting, camera, every_frame]
    path = cache_dir / f"{Path(scenario).stem}-{_key(scenario, settings)}.npz"
    if path.is_file():
        try:
            return _load(path)
        except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as err:
            log.warning("%s: damaged cache file, driving again: %s", path, err)
    driven = list(frames)
    _save(path, driven)
    return driven


def _key(scenario: str, settings: list[object]) -> str:
    digest = hashlib.sha256(scenario_path(scenario).read_bytes())
    digest.update(json.dumps(settings).encode())
    digest.update(_source_digest().encode())
    return digest.hexdigest()[:16]


@cache
def _source_digest() -> str:
    """What the frames depend on in code: the simulator's and the wire's sources."""
    digest = hashlib.sha256()
    for root in (Path(__file__).parent, Path(shared.__file__).parent):
        for source in sorted(root.rglob("*.py")):
            digest.update(str(source.relative_to(root)).encode())
            digest.update(source.read_bytes())
    return digest.hexdigest()


def _save(path: Path, frames: list[LabelledFrame]) -> None:
    """Written beside and renamed, so a run stopped midway leaves no half file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        _write(partial, frames)
        partial.replace(path)
    finally:
        partial.unlink(missing_ok=True)  # a write that failed leaves nothing behind


def _write(partial: Path, frames: list[LabelledFrame]) -> None:
    with partial.open("wb") as out:
        np.savez_compressed(
            out,
            rgb=np.stack([f.rgb for f in frames]) if frames else np.zeros((0, 1, 1, 3), np.uint8),
            category=np.array([f.category for f in frames], dtype=str),
            command=np.array([f.command.value for f in frames], dtype=str),
            valid_for_m=np.array([f.valid_for_m for f in frames], dtype=np.float64),
            then_command=np.array(
                [NO_COMMAND if f.then_command is None else f.then_command.value for f in frames],
                dtype=str,
            ),
        )


def _load(path: Path) -> list[LabelledFrame]:
    with np.load(path) as data:
        columns = [data[name] for name in
                   ("rgb", "category", "command", "valid_for_m", "then_command")]  # fmt: skip
    if len({len(column) for column in columns}) != 1:
        raise ValueError("its arrays differ in length")
    return [
        LabelledFrame(
            str(category),
            Command(str(command)),
            rgb,
            float(valid_for_m),
            None if then == NO_COMMAND else Command(str(then)),
        )
        for rgb, category, command, valid_for_m, then in zip(*columns, strict=True)
    ]
