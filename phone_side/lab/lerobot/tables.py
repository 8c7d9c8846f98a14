"""A LeRobot dataset's episodes and data tables, read and checked for an import: every episode
must name a route label and have as many rows as it says, with actions a route can hold."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from phone_side.lab.lerobot.layout import (
    ROUTE_COLUMNS,
    ROUTE_PREFIX,
    T_NS_KEY,
    TASK_OF_LABEL,
    LeRobotFormatError,
    label_of_task,
)
from shared import Command


@dataclass(frozen=True)
class Episode:
    """What import needs of one row of the episodes table."""

    index: int
    label: Command
    length: int
    video: tuple[int, int]  # (chunk_index, file_index)
    from_timestamp: float
    meta: dict[str, Any]  # codriver/<name> columns, those present


def _read_parquet(path: Path, columns: list[str] | None = None) -> Any:
    """A Parquet table, or LeRobotFormatError naming the file (missing, corrupt, no column)."""
    if not path.is_file():
        raise LeRobotFormatError(f"missing {path}")
    try:
        table = pq.read_table(str(path))
    except (OSError, pa.ArrowException) as e:
        raise LeRobotFormatError(f"corrupt {path}: {str(e).splitlines()[0]}") from None
    missing = [c for c in columns or [] if c not in table.column_names]
    if missing:
        raise LeRobotFormatError(f"{path}: no column {', '.join(missing)}")
    return table


def read_episodes(root: Path, camera: str) -> list[Episode]:
    """Every episode's row, its task mapped to a route label; refuses a task that names none."""
    paths = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not paths:
        raise LeRobotFormatError(f"missing {root / 'meta' / 'episodes'}/*/*.parquet")
    prefix = f"videos/{camera}"
    needed = ["episode_index", "tasks", "length", f"{prefix}/chunk_index"]
    needed += [f"{prefix}/file_index", f"{prefix}/from_timestamp"]
    episodes = [
        _episode(row, prefix, path)
        for path in paths
        for row in _read_parquet(path, needed).to_pylist()
    ]
    return sorted(episodes, key=lambda e: e.index)


def _episode(row: dict[str, Any], prefix: str, path: Path) -> Episode:
    tasks = list(row["tasks"] or [])
    label = label_of_task(tasks[0]) if len(tasks) == 1 else None
    if label is None:
        known = "; ".join(TASK_OF_LABEL.values())
        raise LeRobotFormatError(
            f"{path}: episode {row['episode_index']} has tasks {tasks}, which name no "
            f"route label (one task is needed, such as: {known})"
        )
    meta = {k: row[ROUTE_PREFIX + k] for k in ROUTE_COLUMNS if ROUTE_PREFIX + k in row}
    video = (int(row[f"{prefix}/chunk_index"]), int(row[f"{prefix}/file_index"]))
    from_ts = float(row[f"{prefix}/from_timestamp"])
    return Episode(row["episode_index"], label, row["length"], video, from_ts, meta)


def read_data(root: Path, info: dict[str, Any]) -> dict[str, np.ndarray]:
    """The data tables' columns an import uses, all files, ordered by episode then frame."""
    names = ["episode_index", "frame_index", "timestamp", "action"]
    names += [T_NS_KEY] if T_NS_KEY in info["features"] else []
    paths = sorted((root / "data").glob("*/*.parquet"))
    if not paths:
        raise LeRobotFormatError(f"missing {root / 'data'}/*/*.parquet")
    parts: dict[str, list[np.ndarray]] = {name: [] for name in names}
    for path in paths:
        table = _read_parquet(path, names)
        flat = table.column("action").combine_chunks().flatten().to_numpy(zero_copy_only=False)
        if len(flat) != 2 * table.num_rows:
            raise LeRobotFormatError(f"{path}: action rows are not 2 values each")
        parts["action"].append(flat.reshape(-1, 2).astype(np.float64))
        for name in names:
            if name != "action":
                parts[name].append(table.column(name).to_numpy(zero_copy_only=False))
    data = {name: np.concatenate(values) for name, values in parts.items()}
    order = np.lexsort((data["frame_index"], data["episode_index"]))
    return {name: values[order] for name, values in data.items()}


def episode_rows(data: dict[str, np.ndarray], episode: Episode, root: Path) -> slice:
    """The episode's rows in the sorted data; their count must be the episode's length and
    their actions within a route's range."""
    index = data["episode_index"]
    rows = slice(
        int(np.searchsorted(index, episode.index, "left")),
        int(np.searchsorted(index, episode.index, "right")),
    )
    if rows.stop - rows.start != episode.length:
        raise LeRobotFormatError(
            f"{root / 'data'}: episode {episode.index} has {rows.stop - rows.start} rows, "
            f"the episodes table says {episode.length}"
        )
    steering, throttle = data["action"][rows, 0], data["action"][rows, 1]
    if not (np.all(np.abs(steering) <= 1.0) and np.all((throttle >= 0) & (throttle <= 1))):
        raise LeRobotFormatError(
            f"{root / 'data'}: episode {episode.index} has actions outside steering [-1, 1], "
            "throttle [0, 1]"
        )
    return rows
