"""`codriver-car train --data DIR --out MODEL`: train the policy (torch loads only when run)."""

from __future__ import annotations

import argparse
import json
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the driving policy on a route dataset (the paper's loss)",
        description="Train the policy on DIR (docs/dataset.md) and write MODEL. Interrupted "
        "runs continue with --resume. Prints the validation metrics as JSON at the end.",
    )
    p.add_argument("--data", required=True, help="dataset folder of routes")
    p.add_argument("--out", required=True, help="model file to write (.pt)")
    p.add_argument(
        "--size", default="micro", help="backbone size: micro, micro-half, mini, tiny, small, base"
    )
    p.add_argument("--pretrained", help="local torchvision/timm ViT state dict for the backbone")
    p.add_argument("--camera-profile", help="override the profile the routes name")
    p.add_argument("--epochs", type=int, default=12)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--k", type=float, default=0.5, help="weight of -log p[c] in the loss")
    p.add_argument(
        "--geometry-weight",
        type=float,
        default=0.1,
        help="weight of the auxiliary geometry head (routes from the simulator record the car's "
        "place in the scene; others train without it); 0: the paper's loss alone",
    )
    p.add_argument(
        "--layout-weight",
        type=float,
        default=0.0,
        help="weight of the layout head's error (routes from the simulator record what each "
        "part of the frame shows: floor, wall, obstacle); 0: off",
    )
    p.add_argument(
        "--centre-weight",
        type=float,
        default=0.0,
        help="weight of V's MIDDLE row against the expert's way back to the centre line on "
        "wait frames (routes the recipe's wait rounds record, docs/dataset.md); 0: off",
    )
    p.add_argument(
        "--decide-from",
        choices=("token", "layout"),
        default="token",
        help="what the heads read: the class token (the paper's) or the layout the network "
        "sees in each patch (needs --layout-weight > 0 and simulator routes; docs/policy.md)",
    )
    p.add_argument("--val-frac", type=float, default=0.15, help="routes held out per label")
    p.add_argument("--frame-stride", type=int, default=1, help="use every n-th frame")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    p.add_argument(
        "--augment",
        choices=("basic", "strong"),
        default="basic",
        help="basic: flips and light jitter; strong: also swapped colour channels, grey "
        "frames, sensor noise and JPEG artefacts (docs/policy.md)",
    )
    p.add_argument(
        "--input-norm",
        choices=("fixed", "per_image"),
        default="fixed",
        help="normalise pixels by fixed statistics or by each frame's own (white balance)",
    )
    p.add_argument("--init", help="policy checkpoint to start from instead of random weights")
    p.add_argument(
        "--keep",
        choices=("best", "last"),
        default="best",
        help="the epoch the model file holds: the lowest validation loss, or the last one",
    )
    p.add_argument("--resume", action="store_true", help="continue from MODEL.state if present")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from phone_side.lab.training.augment import AUGMENT_PRESETS
    from phone_side.lab.training.train import TrainConfig, train

    try:
        cfg = TrainConfig(
            data=args.data,
            out=args.out,
            size=args.size,
            pretrained=args.pretrained,
            camera_profile=args.camera_profile,
            epochs=args.epochs,
            batch_size=args.batch_size,
            lr=args.lr,
            k=args.k,
            geometry_weight=args.geometry_weight,
            layout_weight=args.layout_weight,
            centre_weight=args.centre_weight,
            val_frac=args.val_frac,
            frame_stride=args.frame_stride,
            seed=args.seed,
            threads=args.threads,
            augment=AUGMENT_PRESETS[args.augment],
            input_norm=args.input_norm,
            decide_from=args.decide_from,
            init=args.init,
            keep=args.keep,
        )
    except ValueError as e:  # a bad option value
        print(f"codriver-car train: error: {e}")
        return 2
    metrics = train(cfg, resume=args.resume)  # a DatasetError is one line (phone_side.cli)
    print(json.dumps(metrics))
    return 0
