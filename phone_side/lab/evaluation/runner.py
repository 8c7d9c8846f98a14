"""Run batches of trials over CPU cores: spawned worker processes, each with its own zenoh
session (never fork after opening one), simulator and policy."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import queue
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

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


@dataclass(frozen=True)
class Done:
    batch: int
    result: TrialResult


@dataclass(frozen=True)
class Failed:
    batch: int
    error: str


def plan(batches: Sequence[tuple[TrialSettings, Sequence[int]]]) -> list[Task]:
    return [
        Task(index, settings, tuple(seeds[i : i + CHUNK]))
        for index, (settings, seeds) in enumerate(batches)
        for i in range(0, len(seeds), CHUNK)
    ]


def run_batches(
    batches: Sequence[tuple[TrialSettings, Sequence[int]]],
    *,
    session: SessionConfig | None,
    workers: int,
    on_result: Callable[[int, TrialResult], None] | None = None,
) -> list[list[TrialResult]]:
    """Results per batch, in seed order. `session` connects workers to the advisor (None when
    no batch is advised). With `workers` 1 everything runs in this process."""
    results: list[list[TrialResult]] = [[] for _ in batches]
    if not batches:
        return results
    for item in _execute(plan(batches), session, workers):
        if isinstance(item, Failed):
            raise RuntimeError(f"evaluation worker failed: {item.error}")
        results[item.batch].append(item.result)
        if on_result is not None:
            on_result(item.batch, item.result)
    for batch in results:
        batch.sort(key=lambda r: r.seed)
    return results


def _execute(
    tasks: list[Task], session: SessionConfig | None, workers: int
) -> Iterator[Done | Failed]:
    if workers <= 1:
        with _session(session) as opened:
            for task in tasks:
                yield from _drive(task, opened, worker=0)
        return
    context = mp.get_context("spawn")
    todo: mp.Queue[Task | None] = context.Queue()
    done: mp.Queue[Done | Failed] = context.Queue()
    for task in tasks:
        todo.put(task)
    processes = [
        context.Process(target=_worker, args=(n, todo, done, session), daemon=True)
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
    session: SessionConfig | None,
) -> None:  # fmt: skip
    logging.basicConfig(level=logging.WARNING)
    with _session(session) as opened:
        while (task := todo.get()) is not None:
            for item in _drive(task, opened, number):
                done.put(item)


def _session(
    config: SessionConfig | None,
) -> contextlib.AbstractContextManager[zenoh.Session | None]:
    return open_session(config) if config is not None else contextlib.nullcontext()


def _drive(task: Task, session: zenoh.Session | None, worker: int) -> Iterator[Done | Failed]:
    vehicle = f"eval-w{worker}-b{task.batch}-s{task.seeds[0]}"
    try:
        with Driver(task.settings, vehicle=vehicle, session=session) as driver:
            for seed in task.seeds:
                yield Done(task.batch, driver.run(seed))
    except Exception as err:  # crosses a process boundary: the parent stops the run with it
        if not isinstance(err, CodriverError):  # a bug: its traceback helps; a user's error not
            log.exception("trials of %s failed", task.settings.describe())
        yield Failed(task.batch, f"{task.settings.describe()}: {type(err).__name__}: {err}")
