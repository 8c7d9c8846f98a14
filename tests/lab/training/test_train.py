from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import torch

import phone_side.lab.training.train as train_mod
from phone_side.car.dataset import GEOMETRY_FIELDS, DatasetError, load_dataset, read_image_rgb
from phone_side.car.policy.checkpoint import load_checkpoint
from phone_side.car.policy.inference import DrivingPolicy
from phone_side.cli import main
from phone_side.lab.training.augment import AugmentConfig
from phone_side.lab.training.train import TrainConfig, split_routes, state_path, train
from shared import Command
from tests.policy_fixtures import write_synthetic_dataset


def _cfg(data: Path, out: Path, **kw: Any) -> TrainConfig:
    return TrainConfig(**{"epochs": 2, **kw}, data=str(data), out=str(out), batch_size=8, threads=1)


def test_split_is_by_route_and_per_label(tmp_path: Path) -> None:
    routes = load_dataset(write_synthetic_dataset(tmp_path, routes=9, frames=1)).routes
    train_r, val_r = split_routes(routes, 0.34, seed=0)
    assert {r.label for r in val_r} == set(Command)
    assert not {r.id for r in train_r} & {r.id for r in val_r}
    assert len(train_r) + len(val_r) == 9
    assert split_routes(routes, 0.34, seed=0) == (train_r, val_r)


def test_train_writes_a_usable_checkpoint(dataset_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "m.pt"
    metrics = train(_cfg(dataset_dir, out))
    assert metrics["epoch"] == 2 and 0 <= metrics["class_acc"] <= 1
    for c in Command:
        assert f"steer_mse_{c.value}" in metrics and f"throttle_mse_{c.value}" in metrics
    assert not state_path(out).exists()  # the resumable state is removed when training ends
    ckpt = load_checkpoint(out)
    assert ckpt.camera_profile == "sim" and ckpt.train["k"] == 0.5
    assert len(ckpt.train["val_routes"]) == 3 and ckpt.metrics["epoch"] == 2
    frame = read_image_rgb(load_dataset(dataset_dir).routes[0].frames[0].image_path)
    assert -1 <= DrivingPolicy.load(out).act(frame).steering <= 1


@pytest.mark.parametrize(("keep", "epoch"), [("best", 1), ("last", 3)])
def test_the_model_file_keeps_the_best_or_the_last_epoch(
    keep: str, epoch: int, dataset_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    losses = iter([0.1, 0.5, 0.9])  # validation loss rising after the first epoch
    monkeypatch.setattr(train_mod, "evaluate", lambda *a, **k: {"loss": next(losses)})
    train(_cfg(dataset_dir, tmp_path / "m.pt", epochs=3, keep=keep))
    assert load_checkpoint(tmp_path / "m.pt").metrics["epoch"] == epoch
    with pytest.raises(ValueError, match="keep"):
        _cfg(dataset_dir, tmp_path / "x.pt", keep="first")


def test_geometry_head_trains_where_routes_record_geometry(tmp_path: Path) -> None:
    sim = write_synthetic_dataset(tmp_path / "sim", routes=9, frames=4, geometry=True)
    metrics = train(_cfg(sim, tmp_path / "g.pt"))  # on by default
    assert {f"geometry_r2_{name}" for name in GEOMETRY_FIELDS} <= metrics.keys()
    # the checkpoint holds the paper's two heads only: the car never runs the auxiliary one
    assert not any(k.startswith("geometry") for k in load_checkpoint(tmp_path / "g.pt").state_dict)
    off = train(_cfg(sim, tmp_path / "off.pt", geometry_weight=0.0))  # the paper's loss alone
    assert not any(k.startswith("geometry_r2") for k in off)
    car = write_synthetic_dataset(tmp_path / "car", routes=9, frames=4)  # none recorded
    assert not any(k.startswith("geometry_r2") for k in train(_cfg(car, tmp_path / "c.pt")))


def test_layout_head_trains_where_routes_record_a_layout(tmp_path: Path) -> None:
    sim = write_synthetic_dataset(tmp_path / "sim", routes=9, frames=4, layout=True)
    metrics = train(_cfg(sim, tmp_path / "l.pt", layout_weight=1.0, geometry_weight=0.0))
    assert 0.0 <= metrics["layout_acc"] <= 1.0
    assert not any(k.startswith("geometry_r2") for k in metrics)
    assert not any(k.startswith("layout") for k in load_checkpoint(tmp_path / "l.pt").state_dict)
    assert "layout_acc" not in train(_cfg(sim, tmp_path / "off.pt", layout_weight=0.0))
    car = write_synthetic_dataset(tmp_path / "car", routes=9, frames=4)  # none recorded
    assert "layout_acc" not in train(_cfg(car, tmp_path / "c.pt", layout_weight=1.0))
    with pytest.raises(ValueError, match="layout_weight"):
        _cfg(sim, tmp_path / "x.pt", layout_weight=-1.0)


def _mark_waiting(root: Path, labels: set[str]) -> None:
    """Make the routes of `labels` wait routes, as phone_side.lab.training.waits writes them."""
    for meta_file in root.glob("*/route.json"):
        meta = json.loads(meta_file.read_text())
        if meta["label"] in labels:
            meta["extra"] = {**meta.get("extra", {}), "waiting": True}
            meta_file.write_text(json.dumps(meta))


def test_the_centre_weight_teaches_the_middle_row_on_wait_frames(tmp_path: Path) -> None:
    sim = write_synthetic_dataset(tmp_path / "sim", routes=6, frames=6, geometry=True)
    for table in sim.glob("*/geometry.csv"):  # every car 0.4 m right of the centre line
        header, *rows = table.read_text().splitlines()
        table.write_text("\n".join([header, *(f"{r.split(',')[0]},-0.4,0,1,0" for r in rows)]))
    no_flip = AugmentConfig(flip_prob=0.0)  # a flip would put half of them left of it
    kw = {"epochs": 4, "val_frac": 0.0, "geometry_weight": 0.0, "lr": 3e-3, "augment": no_flip}
    assert "centre_steer_mse" not in train(_cfg(sim, tmp_path / "none.pt", centre_weight=5.0, **kw))
    _mark_waiting(sim, {"LEFT", "RIGHT"})
    off = train(_cfg(sim, tmp_path / "off.pt", **kw))
    on = train(_cfg(sim, tmp_path / "on.pt", centre_weight=5.0, **kw))
    assert on["centre_steer_mse"] < 0.5 * off["centre_steer_mse"]
    # the paper's metrics leave the wait frames out: only the MIDDLE routes are left for them
    assert "steer_mse_MIDDLE" in on and "steer_mse_LEFT" not in on
    car = write_synthetic_dataset(tmp_path / "car", routes=6, frames=2)  # no geometry recorded
    _mark_waiting(car, {"LEFT", "RIGHT"})
    assert "centre_steer_mse" not in train(_cfg(car, tmp_path / "c.pt", centre_weight=1.0))
    with pytest.raises(ValueError, match="centre_weight"):
        _cfg(sim, tmp_path / "x.pt", centre_weight=-1.0)


def test_wait_frames_teach_nothing_of_the_papers_loss(dataset_dir: Path, tmp_path: Path) -> None:
    start = tmp_path / "start.pt"
    train(_cfg(dataset_dir, start, epochs=1))
    _mark_waiting(dataset_dir, {"LEFT", "MIDDLE", "RIGHT"})
    quiet = {"geometry_weight": 0.0, "weight_decay": 0.0, "init": str(start), "val_frac": 0.0}
    train(_cfg(dataset_dir, tmp_path / "waits.pt", **quiet))
    before = load_checkpoint(start).state_dict
    after = load_checkpoint(tmp_path / "waits.pt").state_dict
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_a_policy_deciding_from_the_layout_keeps_its_layout_head(tmp_path: Path) -> None:
    sim = write_synthetic_dataset(tmp_path / "sim", routes=9, frames=4, layout=True)
    out = tmp_path / "l.pt"
    metrics = train(_cfg(sim, out, decide_from="layout", layout_weight=1.0))
    assert 0.0 <= metrics["layout_acc"] <= 1.0
    ckpt = load_checkpoint(out)
    assert ckpt.model_config.decide_from == "layout"
    assert {"layout_head.weight", "trunk.0.weight"} <= ckpt.state_dict.keys()  # the car runs it
    frame = read_image_rgb(load_dataset(sim).routes[0].frames[0].image_path)
    assert -1 <= DrivingPolicy.load(out).act(frame).steering <= 1
    car = write_synthetic_dataset(tmp_path / "car", routes=9, frames=4)  # no layout recorded
    with pytest.raises(DatasetError, match="records a layout"):
        train(_cfg(car, tmp_path / "c.pt", decide_from="layout", layout_weight=1.0))
    with pytest.raises(ValueError, match="needs layout_weight > 0"):
        _cfg(sim, tmp_path / "x.pt", decide_from="layout")


def test_resume_after_interruption(
    dataset_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "m.pt"
    real_evaluate = train_mod.evaluate
    calls = {"n": 0}

    def evaluate_then_crash(*args: Any, **kwargs: Any) -> dict[str, float]:
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real_evaluate(*args, **kwargs)

    monkeypatch.setattr(train_mod, "evaluate", evaluate_then_crash)
    with pytest.raises(KeyboardInterrupt):
        train(_cfg(dataset_dir, out))
    assert state_path(out).exists() and load_checkpoint(out).metrics["epoch"] == 1
    monkeypatch.setattr(train_mod, "evaluate", real_evaluate)
    metrics = train(_cfg(dataset_dir, out, seed=99), resume=True)
    assert metrics["epoch"] == 2
    assert load_checkpoint(out).train["seed"] == 0  # the stored config wins over the new one


def test_cli(dataset_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli.pt"
    argv = ["train", "--data", str(dataset_dir), "--out", str(out), "--epochs", "1"]
    argv += ["--batch-size", "8", "--threads", "1", "--k", "2"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["epoch"] == 1
    assert load_checkpoint(out).train["k"] == 2.0


def test_cli_reports_dataset_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "m.pt")]) == 2
    assert "not found" in capsys.readouterr().out
