"""`codriver-car recipe`: the whole making of a shipped policy, from generated scenes to a model.

The `generalist` recipe keeps the paper's protocol and randomizes everything else: one group
ahead with both sides free gives a LEFT and a RIGHT route, the same hall without the group a
MIDDLE route (so the hall's looks say nothing about the route type: only the obstacle does),
every scene drawn fresh by the generator (train split), seen through the phone camera's full
frame and the car's `iphone` crop; the network decides from the layout it sees (floor, wall,
obstacle per patch, learnt from the simulator's ground truth; model.py). Then DAgger: the
trained policy drives new scenes told each route's side, the expert labels the states it
visits, and training goes on from its weights on all the data; before the last round trains,
the policy also drives courses advised late, and what it sees while it waits is kept
(waits.py). Last, every DAgger round's model drives the same train-split courses (check.py)
and the one that drives the most of them ships:
the rounds' models spread widely, and offline loss does not say which drives best. Every step
is skipped when its output is already complete, so an interrupted run continues where it
stopped.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from phone_side.lab.training.check import CHECK_SCENES, check_policy, write_check_scenes

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Recipe:
    description: str
    scenes: int = 20  # `single` scenes (a LEFT and a RIGHT route each) and as many for MIDDLE
    # the MIDDLE routes' scenes: `emptied`, each LEFT / RIGHT scene's twin without its group,
    # or `empty`, halls of their own
    middle: str = "emptied"
    # DAgger rounds: each round's fresh LEFT / RIGHT scenes, (family, count) pairs (and as many
    # MIDDLE ones). The last round's `cluttered` scenes stand things beside the group and move it
    # off the centre line: the swerves the `single` scenes never show; its `furnished` ones put
    # tables among them, where the floor shows under the top (docs/policy.md).
    dagger: tuple[tuple[tuple[str, int], ...], ...] = (
        (("single", 16),),
        (("single", 16),),
        (("cluttered", 24), ("furnished", 12)),
    )
    epochs: int = 8
    dagger_epochs: int = 3
    hz: float = 15.0  # recording (and check) rate: neighbouring frames at 30 Hz are near copies
    camera: str = "iphone"
    size: str = "micro-half"  # a quarter of micro's tokens: four times the epochs an hour gives
    augment: str = "strong"
    input_norm: str = "per_image"
    geometry_weight: float = 0.1  # the auxiliary geometry head (docs/policy.md)
    layout_weight: float = 1.0  # the layout head (docs/policy.md)
    decide_from: str = "layout"  # the heads read the layout, not the class token
    lr: float = 1e-3
    dagger_lr: float = 5e-4
    batch_size: int = 32
    keep: str = "last"  # each round's last epoch: the check, not the val loss, picks (step 5)
    seed: int = 0
    check_scenes: tuple[tuple[str, int], ...] = CHECK_SCENES  # (family, seeds) of check.py
    # The last round also records what its policy sees while it waits for advice this late
    # (waits.py), driving train courses (family, first seed, count; seeds clear of the
    # check's), and V's MIDDLE row learns the way back to the centre line there with this
    # weight (docs/policy.md, "Waiting in the data")
    waits: tuple[tuple[str, int, int], ...] = (
        ("two", 100, 8),
        ("three", 100, 4),
        ("mirror", 108, 4),
    )
    waits_latency_s: float = 8.0
    centre_weight: float = 1.0


RECIPES = {
    "generalist": Recipe("generalist.pt: generated scenes, phone frames, three DAgger rounds"),
    "smoke": Recipe(
        "a minute-long run of every step (tests)",
        scenes=1, dagger=((("single", 1), ("furnished", 1)),), epochs=1, dagger_epochs=1,
        camera="sim",
        check_scenes=(("one", 1),), waits=(("one", 100, 1),), waits_latency_s=2.0,
    ),
}  # fmt: skip


def run_recipe(
    recipe: Recipe, work: Path, out: Path, workers: int = 2, threads: int = 2
) -> dict[str, Any]:
    """Make the model `out` in folder `work`; returns (and writes to work/recipe.json) the
    figures: scenes, routes, frames and seconds of every step, and the final metrics."""
    from phone_side.lab.sim.collect import SteeringNoise, collect
    from phone_side.lab.sim.generate import emptied_twin, write_scenes
    from phone_side.lab.training.augment import AUGMENT_PRESETS
    from phone_side.lab.training.train import TrainConfig, train
    from phone_side.lab.training.waits import collect_waits

    work.mkdir(parents=True, exist_ok=True)
    routes_dir = work / "routes"
    report: dict[str, Any] = {"recipe": asdict(recipe), "steps": []}
    t_start = time.monotonic()

    def step(name: str, t0: float, **figures: Any) -> None:
        entry = {"step": name, "seconds": round(time.monotonic() - t0, 1), **figures}
        report["steps"].append(entry)
        log.info("recipe: %s", json.dumps(entry))

    def scenes(family: str, seeds: range, tag: str) -> list[str]:
        t0 = time.monotonic()
        folder = work / "scenes"
        middle = emptied_twin(family) if recipe.middle == "emptied" else recipe.middle
        paths = write_scenes(folder, family, "train", seeds)
        paths += write_scenes(folder, middle, "train", seeds)
        step(f"scenes {tag}", t0, scenes=len(paths))
        return [str(p) for p in paths]

    def gather(scenario_paths: list[str], tag: str, **kwargs: Any) -> None:
        t0 = time.monotonic()
        summary = collect(
            routes_dir,
            scenario_paths,
            routes=len(scenario_paths) * 3 // 2,  # single: LEFT + RIGHT, the other: MIDDLE
            seed=recipe.seed,
            control_hz=recipe.hz,
            noise=SteeringNoise(),
            camera=recipe.camera,
            workers=workers,
            progress=False,
            **kwargs,
        )
        step(
            f"collect {tag}", t0, routes=summary.written + summary.skipped,
            frames=summary.frames, failed=len(summary.failed),
        )  # fmt: skip

    def waits(model: Path) -> None:
        t0 = time.monotonic()
        courses = []
        for family, first_seed, count in recipe.waits:
            courses += write_scenes(
                work / "scenes", family, "train", range(first_seed, first_seed + count)
            )
        summary = collect_waits(
            routes_dir, [str(c) for c in courses], str(model), recipe.waits_latency_s, recipe.hz,
            seed=recipe.seed, workers=workers,
        )  # fmt: skip
        step(
            "collect waits", t0, courses=len(courses), routes=summary.written, frames=summary.frames
        )

    def fit(model: Path, tag: str, **kwargs: Any) -> dict[str, Any]:
        t0 = time.monotonic()
        metrics = train(
            TrainConfig(
                data=str(routes_dir),
                out=str(model),
                size=recipe.size,
                camera_profile=recipe.camera,
                batch_size=recipe.batch_size,
                keep=recipe.keep,
                seed=recipe.seed,
                threads=threads,
                augment=AUGMENT_PRESETS[recipe.augment],
                input_norm=recipe.input_norm,
                geometry_weight=recipe.geometry_weight,
                layout_weight=recipe.layout_weight,
                decide_from=recipe.decide_from,
                **kwargs,
            ),
            resume=True,
        )
        step(f"train {tag}", t0, samples=metrics.get("samples"), class_acc=metrics.get("class_acc"))
        return metrics

    def check(model: Path, scenes: list[Path]) -> int:
        """Courses `model` drives to the goal (kept in MODEL.check.json: a rerun reads it,
        unless the model was written after it or the courses changed)."""
        saved = model.with_name(model.name + ".check.json")
        courses = [p.stem for p in scenes]
        if not _checked(saved, model, courses):
            t0 = time.monotonic()
            results = check_policy(model, scenes, recipe.camera, recipe.hz, workers)
            failed = [f"{Path(r.scene).stem} {r.outcome} {r.detail}" for r in results if
                      r.outcome != "success"]  # fmt: skip
            passed = len(results) - len(failed)
            saved.write_text(json.dumps({"passed": passed, "failed": failed, "courses": courses}))
            step(f"check {model.stem}", t0, passed=passed, failed=failed)
        return int(json.loads(saved.read_text())["passed"])

    gather(scenes("single", range(recipe.scenes), "round 0"), "round 0")
    model = work / "round0.pt"
    if not trained(model):
        fit(model, "round 0", epochs=recipe.epochs, lr=recipe.lr)
    rounds = [model]
    first = recipe.scenes
    for r, families in enumerate(recipe.dagger, start=1):
        fresh = []  # one collection a round: each family's routes follow the one's before
        for family, count in families:
            fresh += scenes(family, range(first, first + count), f"round {r} {family}")
            first += count
        gather(fresh, f"dagger {r}", policy=str(model), prefix=f"dagger{r}_")
        last = r == len(recipe.dagger)
        if last and recipe.waits:
            waits(model)
        nxt = work / f"round{r}.pt"
        if not trained(nxt):
            fit(
                nxt, f"round {r}", epochs=recipe.dagger_epochs, lr=recipe.dagger_lr,
                init=str(model), centre_weight=recipe.centre_weight if last else 0.0,
            )  # fmt: skip
        model = nxt
        rounds.append(model)
    check_scenes = write_check_scenes(work / "check", recipe.check_scenes)
    # the DAgger rounds compete (round 0 only with none): round 0 has never driven into its
    # own mistakes, never shipped, and its check is the minutes the wait round costs
    first = 1 if len(rounds) > 1 else 0
    passed = [check(m, check_scenes) for m in rounds[first:]]
    best = first + max(range(len(passed)), key=lambda i: (passed[i], i))  # a tie: the later
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(rounds[best], out)
    report["seconds"] = round(time.monotonic() - t_start, 1)
    report["check"] = {
        "courses": len(check_scenes), "rounds": list(range(first, len(rounds))),
        "passed": passed, "chosen": best,
    }  # fmt: skip
    report["model"] = str(out)
    (work / "recipe.json").write_text(json.dumps(report, indent=1) + "\n")
    return report


def _checked(saved: Path, model: Path, courses: list[str]) -> bool:
    """Whether `saved` holds `model`'s check on these courses (files from before the course
    list was kept name none, and are checked again)."""
    if not saved.is_file() or saved.stat().st_mtime < model.stat().st_mtime:
        return False
    return bool(json.loads(saved.read_text()).get("courses") == courses)


def trained(model: Path) -> bool:
    """Whether a round's training finished: its model file is written after every epoch, and
    its resumable state removed only at the end (an interrupted round resumes from it)."""
    from phone_side.lab.training.train import state_path

    return model.is_file() and not state_path(model).exists()


# ---- command line ---------------------------------------------------------------------------


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "recipe",
        help="make a policy from scratch: generated scenes, collection, training, DAgger",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("name", choices=sorted(RECIPES), help="which recipe (docs/policy.md)")
    parser.add_argument("--work", type=Path, required=True, help="folder for scenes and routes")
    parser.add_argument("--out", type=Path, required=True, help="model file to write (.pt)")
    parser.add_argument("--workers", type=int, default=2, help="processes driving routes")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads for training")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    report = run_recipe(RECIPES[args.name], args.work, args.out, max(1, args.workers), args.threads)
    print(f"wrote {args.out} in {report['seconds']:.0f} s ({args.work / 'recipe.json'})")
    return 0
