"""The files an export writes once every episode is in: meta/tasks.parquet, the episodes table,
the JSON files and the Hub's dataset card, each in the form LeRobot and the Hub read."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from phone_side.lab.lerobot.layout import CODEBASE_VERSION, EPISODES_PATH, TASKS_PATH


def write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=4) + "\n")


def write_tasks(root: Path, tasks: dict[str, int]) -> None:
    """meta/tasks.parquet as pandas writes it: task_index with the task as the index, which
    is how LeRobot reads it back (pandas.read_parquet, then .loc[task])."""
    names = sorted(tasks, key=tasks.__getitem__)
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
    }  # fmt: skip
    schema = pa.schema([("task_index", pa.int64()), ("task", pa.string())]).with_metadata(
        {"pandas": json.dumps(pandas_meta)}
    )
    table = pa.table({"task_index": [tasks[t] for t in names], "task": names}, schema)
    path = root / TASKS_PATH
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, str(path))


def write_episodes(root: Path, rows: list[dict[str, Any]]) -> None:
    """The episodes table, a row per episode, all in the first file its rows name."""
    path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), str(path))


def write_card(root: Path, repo_id: str, info: dict[str, Any]) -> None:
    """README.md, a Hub dataset card: the tags and data files the Hub's viewer reads."""
    (root / "README.md").write_text(
        "---\ntask_categories:\n- robotics\ntags:\n- LeRobot\n- codriver\n"
        "configs:\n- config_name: default\n  data_files: data/*/*.parquet\n---\n\n"
        f"# {repo_id}\n\n"
        "A codriver driving dataset (one route per episode, the route label as the task, "
        "`action` = [steering, throttle]) exported by `codriver-car export-lerobot` in the "
        f"LeRobotDataset {CODEBASE_VERSION} layout. After uploading, tag the Hub repository "
        f"`{CODEBASE_VERSION}`: LeRobot looks the version up by tag.\n\n"
        f"```json\n{json.dumps(info, indent=4)}\n```\n"
    )
