"""Train the policy on route datasets with the paper's loss; resumable, with held-out routes.

The split is by route (never by frame: neighbouring frames are near copies) and per label, so
validation sees every route type. Every epoch writes a resumable training state beside the
model; the model file holds the weights with the best validation loss so far, or (`keep`
"last") the last epoch's, where the cosine decay ends.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from phone_side.car.camera_profiles import CameraProfile, get_profile
from phone_side.car.dataset import (
    GEOMETRY_FIELDS,
    LAYOUT_CLASSES,
    LAYOUT_HW,
    Dataset,
    DatasetError,
    Route,
    load_dataset,
    read_image_rgb,
)
from phone_side.car.policy.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from phone_side.car.policy.model import PolicyNet, to_input
from phone_side.car.policy.vit import DECIDE_FROM, INPUT_NORMS, SIZES
from phone_side.lab.sim.expert import keep_centre
from phone_side.lab.training.augment import AugmentConfig, augment_batch
from phone_side.lab.training.loss import (
    centre_frames,
    centre_loss,
    geometry_loss,
    layout_loss,
    layout_shares,
    policy_loss,
)
from phone_side.lab.training.pretrained import (
    PIXEL_STATS,
    detect_format,
    load_pretrained,
    read_state_dict,
)
from shared import Command

log = logging.getLogger(__name__)
UNKNOWN_LAYOUT = 255  # Samples.layout of a frame whose route recorded none


@dataclass(frozen=True)
class TrainConfig:
    data: str
    out: str
    size: str = "micro"  # a key of vit.SIZES
    pretrained: str | None = None  # local torchvision/timm ViT state dict for the backbone
    init: str | None = None  # a policy checkpoint to start from (a DAgger round's last model)
    input_norm: str = "fixed"  # vit.ViTConfig.input_norm
    decide_from: str = "token"  # vit.ViTConfig.decide_from; "layout" needs layout_weight > 0
    camera_profile: str | None = None  # None: the one all routes name
    epochs: int = 12
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.05
    warmup_frac: float = 0.05  # of all steps, linear warm-up before the cosine decay
    k: float = 0.5  # weight of -log p[c] against the two squared action errors
    # weight of the auxiliary geometry head's error (routes that record geometry: simulator);
    # 0 trains the paper's loss alone (docs/policy.md, geometry as an auxiliary target)
    geometry_weight: float = 0.1
    # weight of the layout head's error (routes that record a layout: simulator): the policy's
    # own head when it decides from the layout, else an auxiliary one; 0 turns it off
    # (docs/policy.md, the layout)
    layout_weight: float = 0.0
    # weight of V's MIDDLE row against the expert's way back to the centre line on wait frames
    # (recorded while the car waited for slow advice, docs/dataset.md), which teach nothing of
    # the paper's loss; 0: they teach only the geometry and layout heads (docs/policy.md)
    centre_weight: float = 0.0
    val_frac: float = 0.15  # of each label's routes held out
    frame_stride: int = 1  # use every n-th frame of each route
    seed: int = 0
    threads: int = 2
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    keep: str = "best"  # which epoch the model file holds: "best" validation loss, or "last"

    def __post_init__(self) -> None:
        if self.size not in SIZES:
            raise ValueError(f"unknown size {self.size!r}; known: {sorted(SIZES)}")
        if self.epochs < 1 or self.batch_size < 1 or self.frame_stride < 1:
            raise ValueError("epochs, batch_size and frame_stride must be >= 1")
        if not 0.0 <= self.val_frac < 1.0:
            raise ValueError(f"val_frac must be in [0, 1), got {self.val_frac}")
        weights = (self.k, self.geometry_weight, self.layout_weight, self.centre_weight)
        if min(weights) < 0:
            raise ValueError(
                f"k, geometry_weight, layout_weight and centre_weight must be >= 0: {weights}"
            )
        if self.input_norm not in INPUT_NORMS:
            raise ValueError(f"input_norm must be one of {INPUT_NORMS}, got {self.input_norm!r}")
        if self.decide_from not in DECIDE_FROM:
            raise ValueError(f"decide_from must be one of {DECIDE_FROM}, got {self.decide_from!r}")
        if self.decide_from == "layout" and not self.layout_weight:
            raise ValueError("a policy deciding from the layout needs layout_weight > 0")
        if self.keep not in ("best", "last"):
            raise ValueError(f"keep must be 'best' or 'last', got {self.keep!r}")
        if self.init is not None and self.pretrained is not None:
            raise ValueError("give a checkpoint to start from or pretrained weights, not both")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        d = dict(d)
        d["augment"] = AugmentConfig(**d.get("augment", {}))
        return cls(**d)


def state_path(out: str | Path) -> Path:
    """Where the resumable training state of model `out` lives (removed when training ends)."""
    out = Path(out)
    return out.with_name(out.name + ".state")


def split_routes(
    routes: list[Route], val_frac: float, seed: int
) -> tuple[list[Route], list[Route]]:
    """Per label: hold out round(val_frac * n) routes (>= 1 when n >= 2 and val_frac > 0)."""
    rng = np.random.default_rng(seed)
    train, val = [], []
    for command in Command:
        group = [r for r in routes if r.label is command]
        order = rng.permutation(len(group))
        n_val = round(val_frac * len(group))
        if val_frac > 0 and len(group) >= 2:
            n_val = max(1, n_val)
        val += [group[i] for i in order[:n_val]]
        train += [group[i] for i in order[n_val:]]
    return train, val


@dataclass
class Samples:
    """Preprocessed frames in memory: images (N, 160, 320, 3) uint8 and their targets."""

    images: np.ndarray
    labels: np.ndarray  # (N,) int64, Command.row
    steering: np.ndarray  # (N,) float32
    throttle: np.ndarray  # (N,) float32
    geometry: np.ndarray  # (N, 4) float32, GEOMETRY_FIELDS; NaN rows where a route has none
    layout: np.ndarray  # (N, *LAYOUT_HW) uint8 LAYOUT_CLASSES; UNKNOWN_LAYOUT where none
    waiting: np.ndarray  # (N,) bool: a wait frame (its route's extra says "waiting")

    def __len__(self) -> int:
        return len(self.labels)


def load_samples(routes: list[Route], profile: CameraProfile, stride: int, desc: str) -> Samples:
    frames = [(r.label, f) for r in routes for f in r.frames[::stride]]
    images = np.empty((len(frames), profile.out_height, profile.out_width, 3), np.uint8)
    for i, (_, f) in enumerate(tqdm(frames, desc=f"loading {desc}", unit="img", leave=False)):
        images[i] = profile.apply(read_image_rgb(f.image_path))
    unknown = np.full((1, len(GEOMETRY_FIELDS)), np.nan, np.float32)
    no_layout = np.full((1, *LAYOUT_HW), UNKNOWN_LAYOUT, np.uint8)
    return Samples(
        images=images,
        labels=np.array([c.row for c, _ in frames], np.int64),
        steering=np.array([f.steering for _, f in frames], np.float32),
        throttle=np.array([f.throttle for _, f in frames], np.float32),
        geometry=_per_frame([r.geometry for r in routes], routes, unknown, stride),
        layout=_per_frame([r.layout for r in routes], routes, no_layout, stride),
        waiting=np.array([is_wait_route(r) for r in routes for _ in r.frames[::stride]], bool),
    )


def is_wait_route(route: Route) -> bool:
    """Its frames were recorded while the car waited for advice (phone_side.lab.training.waits):
    their label is the side the expert would take, not the row the car drove on."""
    return route.extra.get("waiting") is True


def _per_frame(
    arrays: list[np.ndarray | None], routes: list[Route], missing: np.ndarray, stride: int
) -> np.ndarray:
    """Each route's per-frame ground truth (rows of `missing` where it recorded none), every
    stride-th frame, in the order of the routes' frames."""
    parts = [
        (a if a is not None else missing.repeat(len(r.frames), 0))[::stride]
        for a, r in zip(arrays, routes, strict=True)
    ]
    return np.concatenate(parts) if parts else missing[:0]


def make_batch(
    s: Samples, idx: np.ndarray, aug: AugmentConfig | None, rng: np.random.Generator
) -> tuple[torch.Tensor, ...]:
    """(x (B, 3, H, W) float, label (B,), steering (B,), throttle (B,), geometry (B, 4),
    layout (B, *LAYOUT_HW) int64, -1 where unknown); augmented if aug."""
    images, labels, steering = s.images[idx], s.labels[idx], s.steering[idx]
    geometry, layout = s.geometry[idx], s.layout[idx]
    if aug is not None:
        commands = [Command.from_row(int(row)) for row in labels]
        images, commands, steering, geometry, layout = augment_batch(
            images, commands, steering, aug, rng, geometry, layout
        )
        labels = np.array([c.row for c in commands], np.int64)
    layout_t = torch.from_numpy(layout.astype(np.int64))
    layout_t[layout_t == UNKNOWN_LAYOUT] = -1
    return (
        to_input(torch.from_numpy(images)),
        torch.from_numpy(labels),
        torch.from_numpy(steering),
        torch.from_numpy(s.throttle[idx]),
        torch.from_numpy(geometry),
        layout_t,
    )


class AuxHeads(torch.nn.Module):
    """The auxiliary heads, trained beside the paper's two: the car's place in the scene
    (GEOMETRY_FIELDS) from the class token, and what each patch shows (LAYOUT_CLASSES) from
    that patch's own token. They teach the backbone what the actions depend on, in terms no
    colour or light changes; the car never runs them, so checkpoints do not keep them. A
    policy that decides from the layout has its own layout head, and that one is scored."""

    def __init__(self, net: PolicyNet, cfg: TrainConfig) -> None:
        super().__init__()
        self.cfg, self.grid_hw = cfg, net.backbone.grid_hw
        dim = net.cfg.dim
        self.geometry = torch.nn.Linear(dim, len(GEOMETRY_FIELDS)) if cfg.geometry_weight else None
        self.layout = None
        if cfg.layout_weight and net.layout_head is None:
            self.layout = torch.nn.Linear(dim, len(LAYOUT_CLASSES))

    def layout_logits(self, tokens: torch.Tensor, own: torch.Tensor | None) -> torch.Tensor | None:
        """The per-patch layout logits to score: the policy's own, else this auxiliary head's
        (None when no layout is trained)."""
        if not self.cfg.layout_weight:
            return None
        if own is not None:
            return own
        assert self.layout is not None  # built whenever the policy has no layout head of its own
        logits: torch.Tensor = self.layout(tokens[:, 1:])
        return logits

    def loss(
        self,
        tokens: torch.Tensor,
        geometry: torch.Tensor,
        layout: torch.Tensor,
        own_layout: torch.Tensor | None,
    ) -> torch.Tensor:
        """Their weighted errors for the backbone's tokens (B, 1 + N, D); own_layout: the
        policy's own layout logits, if it decides from the layout."""
        total = tokens.new_zeros(())
        if self.geometry is not None:
            error = geometry_loss(self.geometry(tokens[:, 0]), geometry)
            total = total + self.cfg.geometry_weight * error
        logits = self.layout_logits(tokens, own_layout)
        if logits is not None:
            total = total + self.cfg.layout_weight * layout_loss(logits, layout, self.grid_hw)
        return total


@torch.inference_mode()
def evaluate(
    net: PolicyNet, s: Samples, k: float, batch_size: int, aux: AuxHeads | None = None
) -> dict[str, float]:
    """Offline metrics: the loss, class accuracy and action MSE of each class's own row of V
    (wait frames left out: they teach none of these), the MIDDLE row's steering error against
    the expert's way back to the centre line on wait frames, and with `aux` the share of each
    geometry field's variance its head explains (R^2) and the share of patches whose main
    layout class its head names."""
    net.train(False)
    sums: dict[str, float] = {"loss": 0.0, "correct": 0.0}
    predicted = []
    layout_hits = layout_patches = 0
    per_class = np.zeros((3, 3))  # rows: class; cols: count, steer sq err, throttle sq err
    centre_sums = np.zeros(2)  # wait frames of other labels with geometry, MIDDLE row's sq err
    rng = np.random.default_rng(0)
    for start in range(0, len(s), batch_size):
        idx = np.arange(start, min(start + batch_size, len(s)))
        x, label, steering, throttle, geometry, layout = make_batch(s, idx, None, rng)
        tokens = net.backbone.tokens(x)
        V, logits, own_layout = net.decide(tokens)
        waiting = torch.from_numpy(s.waiting[idx])
        centre = centre_targets(geometry, waiting)
        taught = centre_frames(label, centre)
        centre_sums += [
            float(taught.sum()),
            float(((V[taught, Command.MIDDLE.row, 0] - centre[taught, 0]) ** 2).sum()),
        ]
        if aux is not None and aux.geometry is not None:
            predicted.append(aux.geometry(tokens[:, 0]).numpy())
        known = layout[:, 0, 0] >= 0
        layout_logits = aux.layout_logits(tokens, own_layout) if aux is not None else None
        if aux is not None and layout_logits is not None and bool(known.any()):
            share = layout_shares(layout[known], len(LAYOUT_CLASSES), aux.grid_hw)
            guess = layout_logits[known].argmax(-1)
            layout_hits += int((guess == share.argmax(-1)).sum())
            layout_patches += guess.numel()
        paper = ~waiting
        V, logits, label = V[paper], logits[paper], label[paper]
        steering, throttle = steering[paper], throttle[paper]
        loss, _ = policy_loss(V, logits, label, steering, throttle, k)
        sums["loss"] += float(loss) * len(label)
        sums["correct"] += float((logits.argmax(-1) == label).sum())
        V_c = V[torch.arange(len(label)), label]  # (B, 2)
        for row in range(3):
            m = label == row
            per_class[row] += [
                float(m.sum()),
                float(((V_c[m, 0] - steering[m]) ** 2).sum()),
                float(((V_c[m, 1] - throttle[m]) ** 2).sum()),
            ]
    n = max(int((~s.waiting).sum()), 1)
    metrics = {"loss": sums["loss"] / n, "class_acc": sums["correct"] / n, "samples": len(s)}
    for c in Command:
        count, steer, thr = per_class[c.row]
        if count:
            metrics[f"steer_mse_{c.value}"] = float(steer / count)
            metrics[f"throttle_mse_{c.value}"] = float(thr / count)
    if centre_sums[0]:
        metrics["centre_steer_mse"] = float(centre_sums[1] / centre_sums[0])
    known = np.isfinite(s.geometry).all(axis=1)
    if predicted and known.sum() > 1:
        target, pred = s.geometry[known], np.concatenate(predicted)[known]
        r2 = 1 - ((pred - target) ** 2).mean(0) / np.maximum(target.var(0), 1e-9)
        fields = zip(GEOMETRY_FIELDS, r2, strict=True)
        metrics.update({f"geometry_r2_{name}": float(v) for name, v in fields})
    if layout_patches:
        metrics["layout_acc"] = layout_hits / layout_patches
    return metrics


def centre_targets(geometry: torch.Tensor, waiting: torch.Tensor) -> torch.Tensor:
    """(B, 2): the expert's MIDDLE action for each wait frame's offset and heading (geometry's
    first two fields), NaN where the frame is not a wait frame or has no geometry."""
    rows = [
        keep_centre(offset, yaw) if wait and math.isfinite(offset + yaw) else (math.nan,) * 2
        for (offset, yaw), wait in zip(geometry[:, :2].tolist(), waiting.tolist(), strict=True)
    ]
    return torch.tensor(rows, dtype=torch.float32).reshape(-1, 2)


def build_net(cfg: TrainConfig) -> PolicyNet:
    if cfg.init is not None:
        start = load_checkpoint(cfg.init)
        net = PolicyNet(start.model_config)
        net.load_state_dict(start.state_dict)
        log.info("starting from the weights of %s", cfg.init)
        return net
    vit_cfg = replace(SIZES[cfg.size], input_norm=cfg.input_norm, decide_from=cfg.decide_from)
    if cfg.pretrained is None:
        return PolicyNet(vit_cfg)
    weights = read_state_dict(cfg.pretrained)
    fmt = detect_format(weights)
    mean, std = PIXEL_STATS[fmt]
    net = PolicyNet(replace(vit_cfg, pixel_mean=mean, pixel_std=std))
    load_pretrained(net.backbone, weights)
    log.info("backbone initialised from %s weights %s", fmt, cfg.pretrained)
    return net


def resolve_profile(cfg: TrainConfig, dataset: Dataset) -> str:
    """The profile to train with: the option, or the single one every route names."""
    names = sorted({r.camera_profile for r in dataset.routes})
    name = cfg.camera_profile
    if name is None:
        if len(names) != 1:
            raise DatasetError(f"routes use several camera profiles {names}; pass --camera-profile")
        name = names[0]
    try:
        return get_profile(name).name
    except ValueError as e:
        raise DatasetError(str(e)) from None


def lr_lambda(total_steps: int, warmup_frac: float) -> Callable[[int], float]:
    """Linear warm-up, then cosine decay to 0 at total_steps (a LambdaLR multiplier)."""
    warmup = max(1, int(warmup_frac * total_steps))

    def f(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        progress = (step - warmup) / max(1, total_steps - warmup)
        return 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))

    return f


def train(cfg: TrainConfig, resume: bool = False) -> dict[str, Any]:
    """Train and write cfg.out; returns the final validation metrics (plus timing figures)."""
    torch.set_num_threads(cfg.threads)
    state_file = state_path(cfg.out)
    state: dict[str, Any] | None = None
    if resume and state_file.is_file():
        state = torch.load(state_file, map_location="cpu", weights_only=True)
        epochs = cfg.epochs
        cfg = replace(TrainConfig.from_dict(state["config"]), epochs=epochs)
        log.info("resuming from %s at epoch %d", state_file, state["epoch"])
    elif resume:
        log.warning("no training state at %s; starting afresh", state_file)

    dataset = load_dataset(cfg.data)
    log.info("dataset %s: %s", cfg.data, dataset.summary())
    if not dataset.routes:
        raise DatasetError(f"no complete routes in {cfg.data}")
    if cfg.decide_from == "layout" and all(r.layout is None for r in dataset.routes):
        raise DatasetError(
            f"no route in {cfg.data} records a layout (layout.npy, the simulator's), and a "
            "policy deciding from the layout learns it from those"
        )
    profile_name = resolve_profile(cfg, dataset)
    profile = get_profile(profile_name)
    train_routes, val_routes = split_routes(dataset.routes, cfg.val_frac, cfg.seed)
    train_s = load_samples(train_routes, profile, cfg.frame_stride, "train")
    val_s = load_samples(val_routes, profile, cfg.frame_stride, "val")
    log.info(
        "train %d frames (%d routes), val %d frames (%d routes: %s)",
        len(train_s),
        len(train_routes),
        len(val_s),
        len(val_routes),
        [r.id for r in val_routes],
    )

    torch.manual_seed(cfg.seed)  # the initial weights too: a rerun makes the same network
    net = build_net(cfg)
    aux = AuxHeads(net, cfg)
    params = [*net.parameters(), *aux.parameters()]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(train_s) / cfg.batch_size)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lr_lambda(cfg.epochs * steps_per_epoch, cfg.warmup_frac)
    )
    start_epoch, best_loss, best_sd, best_metrics = 0, math.inf, None, {}
    train_time_s = 0.0
    if state is not None:
        net.load_state_dict(state["model"])
        aux.load_state_dict(state["aux_heads"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        start_epoch, best_loss = state["epoch"], state["best_loss"]
        best_sd, best_metrics = state["best_model"], state["best_metrics"]
        train_time_s = state["train_time_s"]

    def checkpoint(sd: dict[str, torch.Tensor], metrics: dict[str, Any]) -> Checkpoint:
        return Checkpoint(
            model_config=net.cfg,
            camera_profile=profile_name,
            state_dict=sd,
            train={**cfg.to_dict(), "val_routes": [r.id for r in val_routes]},
            metrics=metrics,
        )

    throughput = 0.0
    for epoch in range(start_epoch, cfg.epochs):
        net.train()
        rng = np.random.default_rng([cfg.seed, epoch])  # per-epoch stream: resume repeats it
        order = rng.permutation(len(train_s))
        t0 = time.monotonic()
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch")
        for step in bar:
            idx = order[step * cfg.batch_size : (step + 1) * cfg.batch_size]
            x, label, steering, throttle, geometry, layout = make_batch(
                train_s, idx, cfg.augment, rng
            )
            tokens = net.backbone.tokens(x)
            V, logits, own_layout = net.decide(tokens)
            waiting = torch.from_numpy(train_s.waiting[idx])
            paper = ~waiting
            loss, parts = policy_loss(
                V[paper], logits[paper], label[paper], steering[paper], throttle[paper], cfg.k
            )
            loss = loss + aux.loss(tokens, geometry, layout, own_layout)
            if cfg.centre_weight:
                target = centre_targets(geometry, waiting)
                loss = loss + cfg.centre_weight * centre_loss(V, label, target)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
            sched.step()
            bar.set_postfix(loss=f"{loss.item():.4f}", nll=f"{parts['nll'].item():.3f}")
        epoch_s = time.monotonic() - t0
        train_time_s += epoch_s
        throughput = len(train_s) / epoch_s
        metrics = evaluate(net, val_s if len(val_s) else train_s, cfg.k, 64, aux)
        metrics.update(epoch=epoch + 1, train_samples_per_s=throughput)
        log.info(
            "epoch %d: %s", epoch + 1, json.dumps({k: round(v, 5) for k, v in metrics.items()})
        )
        if metrics["loss"] < best_loss or not len(val_s) or cfg.keep == "last":
            best_loss, best_metrics = metrics["loss"], metrics
            best_sd = {k: v.clone() for k, v in net.state_dict().items()}
            save_checkpoint(cfg.out, checkpoint(best_sd, best_metrics))
        torch.save(
            {
                "config": cfg.to_dict(),
                "epoch": epoch + 1,
                "model": net.state_dict(),
                "aux_heads": aux.state_dict(),
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "best_loss": best_loss,
                "best_model": best_sd,
                "best_metrics": best_metrics,
                "train_time_s": train_time_s,
            },
            state_file,
        )
    state_file.unlink(missing_ok=True)
    result = {**best_metrics, "train_time_s": train_time_s, "last_train_samples_per_s": throughput}
    log.info("wrote %s: %s", cfg.out, json.dumps(result))
    return result
