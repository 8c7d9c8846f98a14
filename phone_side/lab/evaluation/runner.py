"""Run batches of trials over CPU cores: spawned worker processes, each with its own zenoh
session (never fork after opening one), simulator and policy. With a rerun target, each trial
is a recording of its own: all in one viewer (a URL), or one .rrd per trial in a directory."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import queue
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import zenoh

from phone_side.lab.evaluation.settings import TrialSettings
from phone_side.lab.evaluation.stats import TrialResult
from phone_side.lab.evaluation.trial import Driver
from shared import CodriverError, SessionConfig, open_session

log = logging.getLogger(__name__)

CHUNK = 5  # seeds per task: a worker builds one Driver per chunk


@dataclass(frozen=True)
class Task:
    batch: int  # index of the settings in the caller's list
    settings: TrialSettings
    seeds: tuple[int, ...]
    name: str = ""  # the batch's name, for its trials' recordings


@dataclass(frozen=True)
class Done:
    batch: int
    result: TrialResult


@dataclass(frozen=True)
class Failed:
    batch: int
    error: str


def plan(
    batches: Sequence[tuple[TrialSettings, Sequence[int]]], names: Sequence[str] | None = None
) -> list[Task]:
    return [
        Task(index, settings, tuple(seeds[i : i + CHUNK]), names[index] if names else "")
        for index, (settings, seeds) in enumerate(batches)
        for i in range(0, len(seeds), CHUNK)
    ]


def run_batches(
    batches: Sequence[tuple[TrialSettings, Sequence[int]]],
    *,
    session: SessionConfig | None,
    workers: int,
    on_result: Callable[[int, TrialResult], None] | None = None,
    names: Sequence[str] | None = None,
    rerun: str | None = None,
) -> list[list[TrialResult]]:
    """Results per batch, in seed order. `session` connects workers to the advisor (None when
    no batch is advised). With `workers` 1 everything runs in this process. `rerun`: a viewer's
    URL or a directory, where each trial goes as a recording named by its batch's name (from
    `names`) and seed."""
    results: list[list[TrialResult]] = [[] for _ in batches]
    if not batches:
        return results
    for item in _execute(plan(batches, names), session, workers, rerun):
        if isinstance(item, Failed):
            raise RuntimeError(f"evaluation worker failed: {item.error}")
        results[item.batch].append(item.result)
        if on_result is not None:
            on_result(item.batch, item.result)
    for batch in results:
        batch.sort(key=lambda r: r.seed)
    return results


def _execute(
    tasks: list[Task], session: SessionConfig | None, workers: int, rerun: str | None = None
) -> Iterator[Done | Failed]:
    if workers <= 1:
        with _session(session) as opened:
            for task in tasks:
                yield from _drive(task, opened, 0, rerun)
        return
    context = mp.get_context("spawn")
    todo: mp.Queue[Task | None] = context.Queue()
    done: mp.Queue[Done | Failed] = context.Queue()
    for task in tasks:
        todo.put(task)
    processes = [
        context.Process(target=_worker, args=(n, todo, done, session, rerun), daemon=True)
        for n in range(workers)
    ]
    for process in processes:
        todo.put(None)  # one stop sign per worker, after all the work
        process.start()
    try:
        remaining = sum(len(task.seeds) for task in tasks)
        while remaining:
            try:
                item = done.get(timeout=5.0)
            except queue.Empty:
                if not any(p.is_alive() for p in processes):
                    raise RuntimeError("every evaluation worker exited early") from None
                continue
            if isinstance(item, Done):
                remaining -= 1
            yield item
    finally:
        for process in processes:
            process.join(timeout=10.0)
            if process.is_alive():
                process.terminate()


def _worker(
    number: int, todo: mp.Queue[Task | None], done: mp.Queue[Done | Failed],
    session: SessionConfig | None, rerun: str | None = None,
) -> None:  # fmt: skip
    logging.basicConfig(level=logging.WARNING)
    with _session(session) as opened:
        while (task := todo.get()) is not None:
            for item in _drive(task, opened, number, rerun):
                done.put(item)


def _session(
    config: SessionConfig | None,
) -> contextlib.AbstractContextManager[zenoh.Session | None]:
    return open_session(config) if config is not None else contextlib.nullcontext()


def _drive(
    task: Task, session: zenoh.Session | None, worker: int, rerun: str | None = None
) -> Iterator[Done | Failed]:
    vehicle = f"eval-w{worker}-b{task.batch}-s{task.seeds[0]}"
    try:
        with Driver(task.settings, vehicle=vehicle, session=session) as driver:
            for seed in task.seeds:
                yield Done(task.batch, _trial(driver, task, seed, rerun))
    except Exception as err:  # crosses a process boundary: the parent stops the run with it
        if not isinstance(err, CodriverError):  # a bug: its traceback helps; a user's error not
            log.exception("trials of %s failed", task.settings.describe())
        yield Failed(task.batch, f"{task.settings.describe()}: {type(err).__name__}: {err}")


def _trial(driver: Driver, task: Task, seed: int, rerun: str | None) -> TrialResult:
    """One trial, recorded to `rerun` when given: its ticks wait for the view rather than drop
    (simulation time has no deadline, and the recording is then whole), and the view sends a
    second's ticks at a time (fewer, larger chunks: less CPU a tick)."""
    if rerun is None:
        return driver.run(seed)
    from phone_side.car.rerun_view import RerunView
    from phone_side.lab.sim.map_lines import rerun_map

    name = f"{task.name or task.settings.describe()} seed {seed}"
    with RerunView(trial_recording(rerun, name), name=name, block=True, batch_s=1.0) as view:
        view.log_map(*rerun_map(driver.scenario))
        return driver.run(seed, on_tick=view)


def trial_recording(rerun: str, name: str) -> str:
    """Where a trial's recording goes: the viewer at `rerun` if it is a URL, else the .rrd
    file in the directory `rerun` named after the trial."""
    from phone_side.car.rerun_view import is_url

    if is_url(rerun):
        return rerun
    stem = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-.") or "trial"
    return str(Path(rerun) / f"{stem}.rrd")
