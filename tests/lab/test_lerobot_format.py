"""The LeRobot export writes the documented v3.0 layout (read back with pyarrow, `datasets`
and PyAV, the readers LeRobot itself uses), and the import gives the same routes back."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import av
import datasets
import numpy as np
import pandas as pd  # type: ignore[import-untyped]  # no stubs; LeRobot reads tasks with it
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from phone_side.car.dataset import DatasetError, Route, RouteWriter, load_dataset, read_image_rgb
from phone_side.cli import main
from phone_side.lab.lerobot import shards
from phone_side.lab.lerobot.export import export_lerobot
from phone_side.lab.lerobot.frame_rate import resample_plan
from phone_side.lab.lerobot.importer import import_lerobot
from phone_side.lab.lerobot.layout import LeRobotFormatError, label_of_task, task_of
from shared import Command

H, W = 48, 64
FPS = 20
PERIOD_NS = 1_000_000_000 // FPS
CAMERA = "observation.images.front"
ROUTES = (
    ("r-left", Command.LEFT, 14),
    ("r-middle", Command.MIDDLE, 17),
    ("r-right", Command.RIGHT, 11),
)
DEFAULT_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")
STATS_KEYS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
MAX_MEAN_ABS_DIFF = 6.0  # grey levels: AV1 at CRF 30 gives 3-4 here, a neighbour frame 9+


def frame_image(route: int, i: int) -> np.ndarray:
    """A frame no other frame of the test data resembles: background by route, a bar by frame."""
    image = np.empty((H, W, 3), np.uint8)
    image[:] = (40 + 70 * route, 90, 200 - 60 * route)
    image += np.arange(H, dtype=np.uint8)[:, None, None] // 2  # a gentle vertical gradient
    image[:, 2 + 3 * i : 6 + 3 * i] = (250, 250, 30)  # i < 20 keeps the bar inside
    return image


def write_routes(root: Path, routes: tuple[tuple[str, Command, int], ...] = ROUTES) -> None:
    """Routes at about FPS Hz, each interval off by up to 4 ms, as a real camera delivers."""
    rng = np.random.default_rng(7)
    for k, (route_id, label, n) in enumerate(routes):
        extra = {"scenario": f"S{k:03d}", "seed": k}
        with RouteWriter(
            root, route_id, label=label, source="sim", camera_profile="sim", extra=extra
        ) as w:
            t_ns = 5_000_000_000 * (k + 1)
            for i in range(n):
                t_ns += PERIOD_NS + int(rng.integers(-4_000_000, 4_000_000))
                w.add(frame_image(k, i), t_ns, float(np.sin(i / 3 + k)), 0.1 + 0.05 * i)


def decode(path: Path) -> list[tuple[float, np.ndarray]]:
    """Every frame of a video with its presentation time, as PyAV gives them."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return [(f.time, f.to_ndarray(format="rgb24")) for f in container.decode(stream)]


def mean_abs_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


def hf_features(info: dict[str, Any]) -> datasets.Features:
    """The `datasets` schema LeRobot derives from info.json to load the data files."""
    out = {}
    for key, ft in info["features"].items():
        if ft["dtype"] == "video":
            continue
        value = datasets.Value(ft["dtype"])
        out[key] = value if ft["shape"] == [1] else datasets.List(value, length=ft["shape"][0])
    return datasets.Features(out)


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One source dataset, its export at the measured rate, and the import of that export."""
    base = tmp_path_factory.mktemp("lerobot")
    write_routes(base / "src")
    report = export_lerobot(base / "src", base / "export", repo_id="codriver/test")
    back = import_lerobot(base / "export", base / "back")
    root = base / "export"
    return {
        "base": base,
        "src": load_dataset(base / "src"),
        "root": root,
        "report": report,
        "back": back,
        "info": json.loads((root / "meta" / "info.json").read_text()),
        "episodes": pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet"),
        "data": pq.read_table(root / "data/chunk-000/file-000.parquet"),
    }


# --- layout ---------------------------------------------------------------------------------


def test_info_json_is_v3_with_the_documented_templates(made: dict[str, Any]) -> None:
    info = made["info"]
    assert set(info) == {
        "codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
        "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits",
        "data_path", "video_path", "features",
    }  # fmt: skip
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "codriver"
    assert info["fps"] == FPS and made["report"].fps == FPS and not made["report"].resampled
    assert info["total_episodes"] == 3 and info["total_tasks"] == 3
    assert info["total_frames"] == sum(n for _, _, n in ROUTES)
    assert (info["chunks_size"], info["data_files_size_in_mb"]) == (1000, 100)
    assert info["video_files_size_in_mb"] == 200 and info["splits"] == {"train": "0:3"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert (
        info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    files = sorted(str(p.relative_to(made["root"])) for p in made["root"].rglob("*") if p.is_file())
    assert files == [
        "README.md",
        "data/chunk-000/file-000.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        f"videos/{CAMERA}/chunk-000/file-000.mp4",
    ]
    assert not list(made["base"].glob(".*partial*"))  # the staging folder was renamed


def test_features_declare_every_data_column(made: dict[str, Any]) -> None:
    features = made["info"]["features"]
    assert features["action"] == {
        "dtype": "float32",
        "shape": [2],
        "names": ["steering", "throttle"],
    }
    camera = features[CAMERA]
    assert camera["dtype"] == "video" and camera["shape"] == [H, W, 3]
    assert camera["names"] == ["height", "width", "channels"]
    video = camera["info"]
    assert (video["video.codec"], video["video.pix_fmt"]) == ("av1", "yuv420p")
    assert (video["video.height"], video["video.width"], video["video.fps"]) == (H, W, FPS)
    assert video["video.channels"] == 3 and video["has_audio"] is False
    assert video["is_depth_map"] is False and video["video.g"] == 2 and video["video.crf"] == 30
    for key in DEFAULT_COLUMNS:
        dtype = "float32" if key == "timestamp" else "int64"
        assert features[key] == {"dtype": dtype, "shape": [1], "names": None}
    data_columns = set(made["data"].column_names)
    assert data_columns == {k for k, f in features.items() if f["dtype"] != "video"}


def test_data_table_columns_rows_and_indices(made: dict[str, Any]) -> None:
    data = made["data"]
    schema = {f.name: str(f.type) for f in data.schema}
    assert schema["action"].startswith("fixed_size_list<element: float>[2]")
    assert schema["timestamp"] == "float"
    assert all(schema[k] == "int64" for k in ("frame_index", "episode_index", "index"))
    assert schema["task_index"] == "int64" and schema["codriver.t_ns"] == "int64"
    assert data.num_rows == made["info"]["total_frames"]
    assert pq.ParquetFile(made["root"] / "data/chunk-000/file-000.parquet").num_row_groups == 3
    cols = data.to_pydict()
    assert cols["index"] == list(range(data.num_rows))
    tasks = pd.read_parquet(made["root"] / "meta" / "tasks.parquet")
    for e, route in enumerate(made["src"].routes):
        rows = [i for i, ep in enumerate(cols["episode_index"]) if ep == e]
        assert [cols["frame_index"][i] for i in rows] == list(range(len(route.frames)))
        times = np.array([cols["timestamp"][i] for i in rows])
        np.testing.assert_allclose(times, np.arange(len(rows)) / FPS, atol=1e-6)
        assert [cols["codriver.t_ns"][i] for i in rows] == [f.t_ns for f in route.frames]
        actions = np.array([cols["action"][i] for i in rows])
        expected = [(f.steering, f.throttle) for f in route.frames]
        np.testing.assert_allclose(actions, expected, atol=1e-6)
        task_index = int(tasks.loc[task_of(route.label)].task_index)
        assert {cols["task_index"][i] for i in rows} == {task_index}


def test_datasets_reads_the_data_as_lerobot_does(made: dict[str, Any], tmp_path: Path) -> None:
    files = [str(p) for p in sorted((made["root"] / "data").glob("*/*.parquet"))]
    plain = datasets.load_dataset("parquet", data_files=files, split="train", cache_dir=tmp_path)
    assert len(plain) == made["info"]["total_frames"]
    assert plain.features["action"] == datasets.List(datasets.Value("float32"), length=2)
    # LeRobotDataset loads with the schema info.json declares: every column must be declared.
    typed = datasets.Dataset.from_parquet(
        files, features=hf_features(made["info"]), cache_dir=str(tmp_path)
    )
    assert typed[5]["index"] == 5 and len(typed[5]["action"]) == 2


def test_tasks_table_reads_back_as_lerobot_reads_it(made: dict[str, Any]) -> None:
    path = made["root"] / "meta" / "tasks.parquet"
    table = pq.read_table(path)
    assert {f.name: str(f.type) for f in table.schema} == {"task_index": "int64", "task": "string"}
    tasks = pd.read_parquet(path)  # lerobot's load_tasks, then .loc[task].task_index
    assert tasks.index.name == "task" and list(tasks.columns) == ["task_index"]
    assert sorted(tasks.task_index) == [0, 1, 2]
    by_index = {int(i): str(task) for task, i in tasks.task_index.items()}
    for label in Command:  # each label's sentence is one task, and it maps back to the label
        assert label_of_task(by_index[int(tasks.loc[task_of(label)].task_index)]) is label


def test_episodes_table_is_consistent(made: dict[str, Any]) -> None:
    episodes = made["episodes"]
    video = f"videos/{CAMERA}"
    types = {f.name: str(f.type) for f in episodes.schema}
    ints = ["episode_index", "length", "data/chunk_index", "data/file_index", "dataset_from_index"]
    ints += ["dataset_to_index", f"{video}/chunk_index", f"{video}/file_index"]
    ints += ["meta/episodes/chunk_index", "meta/episodes/file_index"]
    assert all(types[c] == "int64" for c in ints)
    assert types["tasks"] == "list<element: string>"
    assert types[f"{video}/from_timestamp"] == types[f"{video}/to_timestamp"] == "double"
    for key in [*DEFAULT_COLUMNS, "action", "codriver.t_ns", CAMERA]:
        assert {c.rsplit("/", 1)[1] for c in types if c.startswith(f"stats/{key}/")} == STATS_KEYS
    assert episodes.num_rows == 3
    rows = episodes.to_pylist()
    start = 0
    for e, (row, route) in enumerate(zip(rows, made["src"].routes, strict=True)):
        assert row["episode_index"] == e and row["length"] == len(route.frames)
        assert row["tasks"] == [task_of(route.label)]
        assert (row["dataset_from_index"], row["dataset_to_index"]) == (
            start,
            start + row["length"],
        )
        assert row[f"{video}/from_timestamp"] == pytest.approx(start / FPS)
        assert row[f"{video}/to_timestamp"] == pytest.approx((start + row["length"]) / FPS)
        assert row["stats/action/count"] == [row["length"]]
        assert row[f"stats/{CAMERA}/count"] == [row["length"]]
        assert row["codriver/route_id"] == route.id and row["codriver/source"] == "sim"
        assert json.loads(row["codriver/extra"]) == route.extra
        start += row["length"]
    assert start == made["info"]["total_frames"]


def test_stats_json_matches_the_data(made: dict[str, Any]) -> None:
    stats = json.loads((made["root"] / "meta" / "stats.json").read_text())
    assert set(stats) == set(made["info"]["features"])
    assert all(set(s) == STATS_KEYS for s in stats.values())
    actions = np.array(made["data"].column("action").to_pylist())
    np.testing.assert_allclose(stats["action"]["min"], actions.min(axis=0), atol=1e-7)
    np.testing.assert_allclose(stats["action"]["max"], actions.max(axis=0), atol=1e-7)
    np.testing.assert_allclose(stats["action"]["mean"], actions.mean(axis=0), atol=1e-6)
    assert stats["index"]["count"] == [made["info"]["total_frames"]]
    image = stats[CAMERA]
    assert np.array(image["mean"]).shape == (3, 1, 1)
    images = np.stack([read_image_rgb(f.image_path) for r in made["src"].routes for f in r.frames])
    np.testing.assert_allclose(
        np.array(image["mean"]).ravel(), images.mean(axis=(0, 1, 2)) / 255, atol=1e-9
    )
    np.testing.assert_allclose(np.array(image["max"]).ravel(), images.max(axis=(0, 1, 2)) / 255)


def test_video_holds_every_frame_where_the_episodes_say(made: dict[str, Any]) -> None:
    path = made["root"] / f"videos/{CAMERA}/chunk-000/file-000.mp4"
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        assert (stream.codec.canonical_name, stream.pix_fmt) == ("av1", "yuv420p")
    frames = decode(path)
    assert len(frames) == made["info"]["total_frames"]
    assert all(image.shape == (H, W, 3) for _, image in frames)
    np.testing.assert_allclose([t for t, _ in frames], np.arange(len(frames)) / FPS, atol=1e-9)
    sources = [read_image_rgb(f.image_path) for r in made["src"].routes for f in r.frames]
    for row, route in zip(made["episodes"].to_pylist(), made["src"].routes, strict=True):
        begin, end = row[f"videos/{CAMERA}/from_timestamp"], row[f"videos/{CAMERA}/to_timestamp"]
        chosen = [image for t, image in frames if begin - 1e-4 <= t < end - 1e-4]
        assert len(chosen) == len(route.frames)
        for i, image in enumerate(chosen):  # each frame is its own source frame, not a neighbour
            diffs = [mean_abs_diff(image, s) for s in sources]
            assert int(np.argmin(diffs)) == row["dataset_from_index"] + i
            assert diffs[row["dataset_from_index"] + i] < MAX_MEAN_ABS_DIFF


def test_lerobot_style_lookup_finds_each_episode_frame(made: dict[str, Any]) -> None:
    """LeRobot's PyAV reader: seek to the keyframe before from_timestamp + timestamp, decode
    forward, take the nearest frame within its 1e-4 s tolerance."""
    path = made["root"] / f"videos/{CAMERA}/chunk-000/file-000.mp4"
    for row, route in zip(made["episodes"].to_pylist(), made["src"].routes, strict=True):
        for i in (0, len(route.frames) // 2, len(route.frames) - 1):
            query = row[f"videos/{CAMERA}/from_timestamp"] + np.float32(i / FPS)
            with av.open(str(path)) as container:
                stream = container.streams.video[0]
                assert stream.time_base is not None
                container.seek(round(query / stream.time_base) - 1, backward=True, stream=stream)
                loaded = []
                for frame in container.decode(stream):
                    loaded.append((frame.time, frame.to_ndarray(format="rgb24")))
                    if frame.time >= query:
                        break
            t, image = min(loaded, key=lambda x: abs(x[0] - query))
            assert abs(t - query) <= 1e-4
            source = read_image_rgb(route.frames[i].image_path)
            assert mean_abs_diff(image, source) < MAX_MEAN_ABS_DIFF


# --- round trip -----------------------------------------------------------------------------


def assert_same_routes(a: list[Route], b: list[Route], same_t_ns: bool = True) -> None:
    assert [r.id for r in a] == [r.id for r in b]
    for x, y in zip(a, b, strict=True):
        assert (x.label, x.source, x.camera_profile, x.extra) == (
            y.label, y.source, y.camera_profile, y.extra,
        )  # fmt: skip
        assert len(x.frames) == len(y.frames)
        if same_t_ns:
            assert [f.t_ns for f in x.frames] == [f.t_ns for f in y.frames]
        for f, g in zip(x.frames, y.frames, strict=True):
            assert abs(f.steering - g.steering) <= 1e-6 and abs(f.throttle - g.throttle) <= 1e-6
            diff = mean_abs_diff(read_image_rgb(f.image_path), read_image_rgb(g.image_path))
            assert diff < MAX_MEAN_ABS_DIFF


def test_round_trip_gives_the_same_routes(made: dict[str, Any]) -> None:
    back = load_dataset(made["base"] / "back")
    assert made["back"].per_label == {"LEFT": 1, "MIDDLE": 1, "RIGHT": 1}
    assert_same_routes(made["src"].routes, back.routes)


def test_resampling_to_fps(made: dict[str, Any]) -> None:
    base = made["base"]
    src = made["src"].routes
    export_lerobot(base / "src", base / "at10", fps=10)
    export_lerobot(base / "src", base / "at40", fps=40)
    for name, fps in (("at10", 10), ("at40", 40)):
        info = json.loads((base / name / "meta" / "info.json").read_text())
        lengths = pq.read_table(base / name / "meta/episodes/chunk-000/file-000.parquet")["length"]
        expected = [(r.frames[-1].t_ns - r.frames[0].t_ns) * fps // 10**9 + 1 for r in src]
        assert info["fps"] == fps and lengths.to_pylist() == expected
        assert f"# {name}\n" in (base / name / "README.md").read_text()  # no --repo-id
        assert len(decode(base / name / f"videos/{CAMERA}/chunk-000/file-000.mp4")) == sum(expected)
    import_lerobot(base / "at40", base / "at40-back")  # upsampled: frames repeat
    for route, back in zip(src, load_dataset(base / "at40-back").routes, strict=True):
        t = np.array([f.t_ns for f in back.frames])
        assert t[0] == route.frames[0].t_ns  # from the kept start, then at the grid's steps
        np.testing.assert_allclose(np.diff(t), 10**9 / 40, atol=1000)  # float32 timestamps
        assert back.label is route.label
        first = read_image_rgb(back.frames[1].image_path)  # grid 25 ms: still source frame 0
        assert mean_abs_diff(first, read_image_rgb(route.frames[0].image_path)) < MAX_MEAN_ABS_DIFF


def test_plan_takes_the_nearest_frame() -> None:
    ms = 1_000_000
    t = np.array([0, 10, 20, 100, 150], np.int64) * ms
    assert resample_plan(t, 20).tolist() == [0, 2, 3, 4]  # grid 0, 50, 100, 150 ms: 1 drops
    assert resample_plan(np.array([0, 50 * ms]), 40).tolist() == [0, 0, 1]  # tie: earlier
    assert resample_plan(t[:1], 20).tolist() == [0]


def test_files_roll_over_at_the_size_limits(
    made: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    # "1 MB" = 1 byte: a new file once one has bytes
    monkeypatch.setattr(shards, "_BYTES_PER_MB", 1)
    base = made["base"]
    export_lerobot(base / "src", base / "rolled", data_file_mb=1, video_file_mb=1)
    root = base / "rolled"
    rows = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    video = f"videos/{CAMERA}"
    assert [r["data/file_index"] for r in rows] == [0, 1, 2]  # row sizes are known at once
    files = [r[f"{video}/file_index"] for r in rows]  # the encoder hands out bytes later
    assert (
        files == sorted(files)
        and files[-1] >= 1
        and len(list((root / video).rglob("*.mp4"))) == len(set(files))
    )
    for file_index in set(files):
        in_file = [r for r in rows if r[f"{video}/file_index"] == file_index]
        frames = decode(root / video / f"chunk-000/file-{file_index:03d}.mp4")
        assert len(frames) == sum(r["length"] for r in in_file)
        assert in_file[0][f"{video}/from_timestamp"] == 0.0  # each file's clock starts at 0
        assert frames[-1][0] < in_file[-1][f"{video}/to_timestamp"]
    for row in rows:
        data = pq.read_table(root / f"data/chunk-000/file-{row['data/file_index']:03d}.parquet")
        assert data["index"].to_pylist() == list(
            range(row["dataset_from_index"], row["dataset_to_index"])
        )
    import_lerobot(root, base / "rolled-back")
    assert_same_routes(made["src"].routes, load_dataset(base / "rolled-back").routes)


# --- bad input ------------------------------------------------------------------------------


def broken_copy(made: dict[str, Any], tmp_path: Path) -> Path:
    copy = tmp_path / "copy"
    shutil.copytree(made["root"], copy)
    return copy


def test_missing_info_json(made: dict[str, Any], tmp_path: Path) -> None:
    copy = broken_copy(made, tmp_path)
    (copy / "meta" / "info.json").unlink()
    with pytest.raises(LeRobotFormatError, match=r"missing .*meta/info\.json"):
        import_lerobot(copy, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_not_v3(made: dict[str, Any], tmp_path: Path) -> None:
    copy = broken_copy(made, tmp_path)
    info = json.loads((copy / "meta" / "info.json").read_text())
    (copy / "meta" / "info.json").write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    with pytest.raises(DatasetError, match=r"info\.json: codebase_version 'v2\.1'"):
        import_lerobot(copy, tmp_path / "out")


def test_unknown_task(made: dict[str, Any], tmp_path: Path) -> None:
    copy = broken_copy(made, tmp_path)
    path = copy / "meta/episodes/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    tasks = pa.array([["pass the obstacle on the left"], ["pick up the cube"], ["right"]])
    pq.write_table(table.set_column(table.column_names.index("tasks"), "tasks", tasks), path)
    with pytest.raises(
        LeRobotFormatError, match=r"file-000\.parquet: episode 1 .*pick up the cube"
    ):
        import_lerobot(copy, tmp_path / "out")
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob(".out*"))


def test_task_words() -> None:
    assert label_of_task("  Pass the obstacle on the LEFT. ") is Command.LEFT
    assert label_of_task("straight") is Command.MIDDLE
    assert label_of_task("pick up the cube") is None
    assert label_of_task("left cube") is None


def test_action_of_other_size(made: dict[str, Any], tmp_path: Path) -> None:
    copy = broken_copy(made, tmp_path)
    info = json.loads((copy / "meta" / "info.json").read_text())
    info["features"]["action"]["shape"] = [6]
    (copy / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(LeRobotFormatError, match=r"action has shape \[6\]; a route needs 2"):
        import_lerobot(copy, tmp_path / "out")


def test_missing_video(made: dict[str, Any], tmp_path: Path) -> None:
    copy = broken_copy(made, tmp_path)
    (copy / f"videos/{CAMERA}/chunk-000/file-000.mp4").unlink()
    with pytest.raises(LeRobotFormatError, match=r"missing .*file-000\.mp4"):
        import_lerobot(copy, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_corrupt_data_file(made: dict[str, Any], tmp_path: Path) -> None:
    copy = broken_copy(made, tmp_path)
    (copy / "data/chunk-000/file-000.parquet").write_bytes(b"not parquet")
    with pytest.raises(LeRobotFormatError, match=r"corrupt .*data/chunk-000/file-000\.parquet"):
        import_lerobot(copy, tmp_path / "out")


def test_a_corrupt_image_stops_the_export_and_leaves_nothing(
    made: dict[str, Any], tmp_path: Path
) -> None:
    src = tmp_path / "src"
    shutil.copytree(made["base"] / "src", src)
    (src / "r-middle" / "images" / "000005.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(DatasetError, match=r"corrupt image .*r-middle/images/000005\.jpg"):
        export_lerobot(src, tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src"]


def test_existing_output_folders_are_refused(made: dict[str, Any], tmp_path: Path) -> None:
    (tmp_path / "taken").mkdir()
    with pytest.raises(LeRobotFormatError, match="already exists"):
        export_lerobot(made["base"] / "src", tmp_path / "taken")
    with pytest.raises(LeRobotFormatError, match="already exists"):
        import_lerobot(made["root"], tmp_path / "taken")
    assert list((tmp_path / "taken").iterdir()) == []


def test_mixed_rates_need_fps(tmp_path: Path) -> None:
    write_routes(tmp_path / "src", ROUTES[:2])
    with RouteWriter(
        tmp_path / "src", "slow", label=Command.LEFT, source="sim", camera_profile="sim"
    ) as w:
        for i in range(6):
            w.add(frame_image(2, i), 10**9 * (i + 1) // 5, 0.0, 0.5)  # 5 Hz among 20 Hz routes
    with pytest.raises(LeRobotFormatError, match=r"slow: frames come at 5\.0 Hz.*--fps"):
        export_lerobot(tmp_path / "src", tmp_path / "out")
    assert export_lerobot(tmp_path / "src", tmp_path / "out", fps=20).episodes == 3


def test_images_of_different_sizes_are_refused(tmp_path: Path) -> None:
    write_routes(tmp_path / "src", ROUTES[:2])
    with RouteWriter(
        tmp_path / "src", "big", label=Command.LEFT, source="car", camera_profile="resize"
    ) as w:
        w.add(np.zeros((2 * H, 2 * W, 3), np.uint8), 1, 0.0, 0.5)
    with pytest.raises(LeRobotFormatError, match=r"big: images are 128x96 \(WxH\)"):
        export_lerobot(tmp_path / "src", tmp_path / "out")


# --- command line ---------------------------------------------------------------------------


def test_cli_export_and_import(
    made: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = str(made["base"] / "src")
    assert main(["export-lerobot", src, "--out", str(tmp_path / "le"), "--repo-id", "me/cars"]) == 0
    assert capsys.readouterr().out.startswith(
        f"wrote {tmp_path / 'le'}: 3 episodes, 42 frames at 20 fps"
    )
    assert "# me/cars" in (tmp_path / "le" / "README.md").read_text()
    assert main(["import-lerobot", str(tmp_path / "le"), "--out", str(tmp_path / "back")]) == 0
    assert "3 routes ({'LEFT': 1, 'MIDDLE': 1, 'RIGHT': 1}), 42 frames" in capsys.readouterr().out
    assert main(["import-lerobot", str(tmp_path / "le"), "--out", str(tmp_path / "back")]) == 2
    (line,) = capsys.readouterr().out.strip().splitlines()
    assert line.startswith("codriver-car import-lerobot: error: output folder already exists")
    assert main(["export-lerobot", str(tmp_path / "nothing"), "--out", str(tmp_path / "x")]) == 2
    (line,) = capsys.readouterr().out.strip().splitlines()
    assert line.startswith("codriver-car export-lerobot: error: dataset folder not found")


def test_a_route_without_frames_is_no_episode(made: dict[str, Any], tmp_path: Path) -> None:
    src = tmp_path / "src"
    shutil.copytree(made["base"] / "src", src)
    with RouteWriter(src, "zz-empty", label=Command.LEFT, source="car", camera_profile="sim"):
        pass  # a route started and stopped at once
    report = export_lerobot(src, tmp_path / "le")
    assert (report.episodes, report.skipped_empty) == (3, 1)
    assert "0 incomplete and 1 empty routes skipped" in report.summary()
