"""The vision bench's frame cache gives back what was driven, and drives again whenever what the
frames depend on changed or its file is damaged, so a run never scores stale frames."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from phone_side.lab.sim import frame_cache
from phone_side.lab.sim.labelled import LabelledFrame
from shared import Command


@pytest.fixture
def drives(monkeypatch: pytest.MonkeyPatch) -> list[tuple[object, ...]]:
    """Each drive the cache asks for, answered with two made-up frames (no simulator)."""
    asked: list[tuple[object, ...]] = []

    def fake(scenario: str, seed: int, every: int, lighting: str | None,
             camera: str, every_frame: bool) -> Iterator[LabelledFrame]:  # fmt: skip
        asked.append((scenario, seed, every, lighting, camera, every_frame))
        rgb = np.full((4, 6, 3), seed, np.uint8)
        yield LabelledFrame("decide", Command.LEFT, rgb, 1.5, Command.RIGHT)
        yield LabelledFrame("middle", Command.MIDDLE, rgb + 1, 0.0, None)

    monkeypatch.setattr(frame_cache, "oracle_frames",
                        lambda s, seed, every, lighting, *, camera, every_frame:
                        fake(s, seed, every, lighting, camera, every_frame))  # fmt: skip
    return asked


@pytest.fixture
def scene(tmp_path: Path) -> str:
    path = tmp_path / "scene.json"
    path.write_text('{"name": "a"}')
    return str(path)


def _frames(cache: Path | None, scene: str, seed: int = 0) -> list[LabelledFrame]:
    return list(frame_cache.labelled_frames(cache, scene, seed, 3, None, "iphone", True))


def _same(a: list[LabelledFrame], b: list[LabelledFrame]) -> bool:
    return len(a) == len(b) and all(
        (x.category, x.command, x.valid_for_m, x.then_command)
        == (y.category, y.command, y.valid_for_m, y.then_command)
        and np.array_equal(x.rgb, y.rgb)
        for x, y in zip(a, b, strict=True)
    )


def test_a_drive_is_read_back_as_driven(
    tmp_path: Path, scene: str, drives: list[tuple[object, ...]]
) -> None:
    first = _frames(tmp_path / "cache", scene)
    second = _frames(tmp_path / "cache", scene)
    assert len(drives) == 1
    assert _same(first, second)
    assert second[1].then_command is None and second[0].then_command is Command.RIGHT


def test_other_settings_or_another_scene_file_drive_again(
    tmp_path: Path, scene: str, drives: list[tuple[object, ...]]
) -> None:
    cache = tmp_path / "cache"
    _frames(cache, scene)
    assert _frames(cache, scene, seed=1)[0].rgb.max() == 1  # seed 1's frames, not seed 0's
    Path(scene).write_text('{"name": "b"}')
    _frames(cache, scene)
    assert [seed for _, seed, *_ in drives] == [0, 1, 0]


def test_a_change_to_the_simulators_source_drives_again(
    tmp_path: Path, scene: str, drives: list[tuple[object, ...]], monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = tmp_path / "cache"
    _frames(cache, scene)
    monkeypatch.setattr(frame_cache, "_source_digest", lambda: "the sources as edited")
    _frames(cache, scene)
    _frames(cache, scene)
    assert len(drives) == 2


def test_a_write_that_fails_leaves_no_file(
    tmp_path: Path, scene: str, drives: list[tuple[object, ...]], monkeypatch: pytest.MonkeyPatch
) -> None:
    def full_disk(partial: Path, frames: object) -> None:
        partial.write_bytes(b"half")
        raise OSError("No space left on device")

    monkeypatch.setattr(frame_cache, "_write", full_disk)
    with pytest.raises(OSError, match="No space"):
        _frames(tmp_path / "cache", scene)
    assert not list((tmp_path / "cache").iterdir())


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_a_damaged_file_is_driven_again_and_replaced(
    tmp_path: Path, scene: str, drives: list[tuple[object, ...]],
    caplog: pytest.LogCaptureFixture, damage: str,
) -> None:  # fmt: skip
    cache = tmp_path / "cache"
    first = _frames(cache, scene)
    (stored,) = cache.glob("*.npz")
    whole = stored.read_bytes()
    stored.write_bytes(b"not a zip" if damage == "garbage" else whole[: len(whole) // 2])
    with caplog.at_level(logging.WARNING):
        again = _frames(cache, scene)
    assert "damaged cache file" in caplog.text
    assert _same(first, again) and len(drives) == 2
    assert _same(_frames(cache, scene), first) and len(drives) == 2  # replaced: read again


def test_without_a_cache_every_run_drives(
    tmp_path: Path, scene: str, drives: list[tuple[object, ...]]
) -> None:
    _frames(None, scene)
    _frames(None, scene)
    assert len(drives) == 2 and not list(tmp_path.glob("**/*.npz"))
