"""The LeRobotDataset v3.0 layout that export and import share, so both read one definition:
LeRobot's path templates and limits, our columns and features, a route label's task sentence,
and info.json. Everything unreadable raises LeRobotFormatError naming the file.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import pyarrow as pa

from phone_side.car.dataset import DatasetError
from shared import Command

log = logging.getLogger(__name__)

CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "codriver"
CAMERA_KEY = "observation.images.front"
T_NS_KEY = "codriver.t_ns"  # the capture time, so an import gives a route's t_ns back
ACTION_NAMES = ("steering", "throttle")
ROUTE_PREFIX = "codriver/"  # the episodes table's columns that keep a route's own fields
ROUTE_COLUMNS = ("route_id", "source", "camera_profile", "extra")
NS_PER_S = 1_000_000_000

# LeRobot's defaults (lerobot/datasets/utils.py), the same path templates, the same limits.
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
VIDEO_FILE_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"

# The route label as an instruction a language-conditioned policy reads.
TASK_OF_LABEL = {
    Command.LEFT: "pass the obstacle on the left",
    Command.MIDDLE: "drive straight, there is no obstacle",
    Command.RIGHT: "pass the obstacle on the right",
}

# The data table's columns, in the order of info.json's features.
DATA_SCHEMA = pa.schema(
    [
        ("action", pa.list_(pa.float32(), 2)),
        (T_NS_KEY, pa.int64()),
        ("timestamp", pa.float32()),
        ("frame_index", pa.int64()),
        ("episode_index", pa.int64()),
        ("index", pa.int64()),
        ("task_index", pa.int64()),
    ]
)


class LeRobotFormatError(DatasetError):
    """A LeRobot dataset (or an export's input or output) that cannot be used; names the file."""


def task_of(label: Command) -> str:
    """The task sentence an episode of this route label gets."""
    return TASK_OF_LABEL[label]


def label_of_task(task: str) -> Command | None:
    """The route label a task names, None if none: our sentences (case, spacing and a final
    full stop do not matter) or a single word such as 'left' or 'straight'."""
    words = " ".join(task.strip().rstrip(".").lower().split())
    for label, sentence in TASK_OF_LABEL.items():
        if words == sentence:
            return label
    return Command.from_word(words) if " " not in words else None


def build_features(height: int, width: int, video_info: dict[str, Any]) -> dict[str, Any]:
    """info.json's `features`: ours, then the five every LeRobot dataset has."""
    scalar = {"shape": [1], "names": None}
    return {
        "action": {"dtype": "float32", "shape": [2], "names": list(ACTION_NAMES)},
        CAMERA_KEY: {
            "dtype": "video",
            "shape": [height, width, 3],
            "names": ["height", "width", "channels"],
            "info": video_info,
        },
        T_NS_KEY: {"dtype": "int64", **scalar},
        "timestamp": {"dtype": "float32", **scalar},
        "frame_index": {"dtype": "int64", **scalar},
        "episode_index": {"dtype": "int64", **scalar},
        "index": {"dtype": "int64", **scalar},
        "task_index": {"dtype": "int64", **scalar},
    }


def build_info(
    *,
    episodes: int,
    frames: int,
    tasks: int,
    fps: int,
    data_file_mb: int,
    video_file_mb: int,
    features: dict[str, Any],
) -> dict[str, Any]:
    """meta/info.json: the totals, the file limits and templates, the features."""
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": episodes,
        "total_frames": frames,
        "total_tasks": tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": data_file_mb,
        "video_files_size_in_mb": video_file_mb,
        "fps": fps,
        "splits": {"train": f"0:{episodes}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": features,
    }


def read_info(root: Path) -> dict[str, Any]:
    """meta/info.json, checked to be v3 and to hold what a route needs."""
    path = root / INFO_PATH
    if not path.is_file():
        raise LeRobotFormatError(f"missing {path}: not a LeRobot dataset")
    try:
        info = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise LeRobotFormatError(f"corrupt {path}: {e}") from None
    if not isinstance(info, dict):
        raise LeRobotFormatError(f"{path} is not a JSON object")
    _check_info(info, path)
    return info


def _check_info(info: dict[str, Any], path: Path) -> None:
    version = str(info.get("codebase_version"))
    if not version.startswith("v3."):
        raise LeRobotFormatError(
            f"{path}: codebase_version {version!r}; only LeRobotDataset v3.x is read "
            "(lerobot's convert_dataset_v21_to_v30 converts v2.1)"
        )
    for key in ("fps", "features", "data_path", "video_path"):
        if not info.get(key):
            raise LeRobotFormatError(f"{path}: no {key!r}")
    action = info["features"].get("action") or {}
    if list(action.get("shape", [])) != [2]:
        raise LeRobotFormatError(
            f"{path}: action has shape {action.get('shape')}; a route needs 2 values "
            "(steering, throttle)"
        )
    names = action.get("names")
    if names and list(names) != list(ACTION_NAMES):
        log.warning("%s: action names %s are read as %s", path, names, list(ACTION_NAMES))
