"""Policy figures: forward latency per backbone size at 320x160 and training throughput.

    python -m bench.policy                 # readable table
    python -m bench.policy --json          # ... and one JSON object as the last line

Each of `--layout-sizes` gets a second row with heads that decide from the layout
(model.py), beside its class-token row: the `x token` ratio is measured in the same run. That
row also times the decision made on the layout and its mirror, as the car's `--mirror decision`
runs it, and a batch of 2, a frame and its mirror image, as `--mirror average` runs it (`xN`:
against batch 1 in the same run).

Latency: batch 1, `--threads` torch threads (2 by default, as on the car), inference mode,
p50/p99 over `--iters` calls after warm-up. Training: samples/s of forward + backward + AdamW
on random 320x160 batches with the paper's loss (data loading excluded; `codriver-car train`
logs its end-to-end figure per epoch).
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import torch

from bench.report import add_json_flag, emit_json
from phone_side.car.policy.model import PolicyNet
from phone_side.car.policy.vit import SIZES
from phone_side.lab.training.loss import policy_loss


def percentile(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, round(q * (len(values) - 1)))]


def forward_latency_ms(net: PolicyNet, iters: int, batch: int = 1) -> tuple[float, float]:
    x = torch.rand(batch, 3, *net.cfg.image_hw)
    times_ms = []
    with torch.inference_mode():
        for _ in range(max(3, iters // 10)):
            net(x)
        for _ in range(iters):
            t0 = time.perf_counter_ns()
            net(x)
            times_ms.append((time.perf_counter_ns() - t0) / 1e6)
    return statistics.median(times_ms), percentile(times_ms, 0.99)


def train_samples_per_s(net: PolicyNet, batch: int, steps: int) -> float:
    net.train()
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4)
    x = torch.rand(batch, 3, *net.cfg.image_hw)
    label = torch.randint(0, 3, (batch,))
    steering, throttle = torch.rand(batch) * 2 - 1, torch.rand(batch)

    def step() -> None:
        V, logits = net(x)
        loss, _ = policy_loss(V, logits, label, steering, throttle, 0.5)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step()  # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return batch * steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES))
    parser.add_argument("--train-sizes", nargs="*", default=["micro", "micro-half", "mini"])
    parser.add_argument("--layout-sizes", nargs="*", default=["micro-half"], choices=list(SIZES))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--iters", type=int, default=100, help="timed forward calls per size")
    parser.add_argument("--batch", type=int, default=32, help="training batch size")
    parser.add_argument("--train-steps", type=int, default=5)
    add_json_flag(parser)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    rows = []
    variants = [(name, "token") for name in args.sizes]
    variants += [(name, "layout") for name in args.layout_sizes]
    token_p50: dict[str, float] = {}
    for name, decide_from in variants:
        mirror = decision = None
        cfg = replace(SIZES[name], decide_from=decide_from)
        net = PolicyNet(cfg).eval()
        iters = args.iters if cfg.dim < 384 else max(10, args.iters // 5)  # big ones are slow
        p50, p99 = forward_latency_ms(net, iters)
        row = {
            "size": name,
            "decide_from": decide_from,
            "dim": cfg.dim,
            "depth": cfg.depth,
            "heads": cfg.heads,
            "params_m": sum(p.numel() for p in net.parameters()) / 1e6,
            "tokens": 1 + cfg.grid_hw[0] * cfg.grid_hw[1],
            "forward_p50_ms": p50,
            "forward_p99_ms": p99,
            "train_samples_per_s": None,
        }
        if name in args.train_sizes:
            row["train_samples_per_s"] = train_samples_per_s(net, args.batch, args.train_steps)
        if decide_from == "token":
            token_p50[name] = p50
        else:
            if name in token_p50:
                row["forward_p50_x_token"] = p50 / token_p50[name]
            net.eval()  # after training's timing, as the one-frame row was timed
            mirror = row["mirror_p50_ms"] = forward_latency_ms(net, iters, batch=2)[0]
            net.mirror_decision = True
            decision = row["decision_p50_ms"] = forward_latency_ms(net, iters)[0]
        rows.append(row)
        train = row["train_samples_per_s"]
        ratio = row.get("forward_p50_x_token")
        print(
            f"{name:>10} {decide_from:>6}  dim {cfg.dim:>3} depth {cfg.depth:>2} "
            f"heads {cfg.heads:>2}  {row['params_m']:6.2f} M params  "
            f"forward p50 {p50:8.2f} ms  p99 {p99:8.2f} ms  "
            + (f"(x{ratio:.2f} token)  " if ratio is not None else "")
            + (
                f"decision mirrored p50 {decision:.2f} ms (x{decision / p50:.2f})  "
                f"mirrored p50 {mirror:.2f} ms (x{mirror / p50:.2f})  "
                if mirror is not None and decision is not None
                else ""
            )
            + (f"train {train:6.1f} samples/s" if train is not None else ""),
            flush=True,
        )
    result = {
        "bench": "policy",
        "image_hw": list(SIZES["micro"].image_hw),
        "threads": args.threads,
        "batch": 1,
        "train_batch": args.batch,
        "torch": torch.__version__,
        "sizes": rows,
    }
    emit_json(args, result)


if __name__ == "__main__":
    main()
