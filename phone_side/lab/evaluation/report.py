"""Tables, JSON and plots of evaluation results."""

from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from phone_side.lab.evaluation.stats import Summary, TrialResult, summarize
from phone_side.lab.evaluation.suite import Batch

HEADER = (
    "setting", "success", "95 % CI", "outcomes", "mean time s", "advised", "age p50/p90 s",
    "frames/s", "answered",
)  # fmt: skip


def rows(batches: Sequence[Batch], summaries: Sequence[Summary]) -> list[tuple[str, ...]]:
    table: list[tuple[str, ...]] = []
    for batch, summary in zip(batches, summaries, strict=True):
        low, high = summary.ci95
        ages = f"{summary.age_s['p50']:.2f}/{summary.age_s['p90']:.2f}" if summary.age_s else "-"
        table.append(
            (
                batch.name,
                f"{summary.successes}/{summary.trials} ({summary.success_rate:.0%})",
                f"{low:.0%}-{high:.0%}",
                ", ".join(f"{cause} {n}" for cause, n in summary.outcomes.items()),
                "-" if summary.mean_time_s is None else f"{summary.mean_time_s:.1f}",
                f"{summary.advised_share:.0%}",
                ages,
                "-" if summary.frames_per_s is None else f"{summary.frames_per_s:.1f}",
                "-" if summary.answered_share is None else f"{summary.answered_share:.0%}",
            )
        )
    return table


def print_summaries(
    batches: Sequence[Batch], results: Sequence[Sequence[TrialResult]]
) -> list[Summary]:
    summaries = [summarize(batch_results) for batch_results in results]
    table = rows(batches, summaries)
    widths = [max(len(h), *(len(r[i]) for r in table)) for i, h in enumerate(HEADER)]
    print("  ".join(h.ljust(w) for h, w in zip(HEADER, widths, strict=True)))
    print("  ".join("-" * w for w in widths))
    for row in table:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)))
    return summaries


def markdown_table(batches: Sequence[Batch], summaries: Sequence[Summary]) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(row) + " |" for row in rows(batches, summaries)]
    return "\n".join(lines) + "\n"


def write_suite_outputs(
    out: Path, batches: Sequence[Batch], summaries: Sequence[Summary], payload: dict[str, Any]
) -> None:
    """results.json, results.md, and a plot: success against latency where batches differ in
    latency only (the paper suite's sweep), else success per setting (the tuning suite)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(payload, indent=2))
    pairs = list(zip(batches, summaries, strict=True))
    by_family = family_table(pairs)
    (out / "results.md").write_text(by_family + "\n" + markdown_table(batches, summaries))
    sweep = [(b, s) for b, s in pairs if "latency" in b.name and b.settings.scenario == "zigzag"]
    if len({b.settings.latency_s for b, _ in sweep}) > 1:
        points = [(_series(b), b.settings.latency_s, s) for b, s in sweep]
        plot_latency_sweep(out / "latency.png", points, "zigzag success rate (95 % CI)")
    elif len(pairs) > 1:
        plot_settings(out / "settings.png", pairs)


def family_table(pairs: Sequence[tuple[Batch, Summary]]) -> str:
    """Successes per scene family and advisor, for batches on generated scenes (named
    `<split>-<family>-<seed> <advisor>`); empty when there are none."""
    counts: dict[str, dict[str, list[int]]] = {}
    advisors: list[str] = []
    for batch, summary in pairs:
        scene, _, advisor = batch.name.partition(" ")
        parts = scene.split("-")
        if len(parts) != 3 or parts[0] not in ("train", "val", "test"):
            continue
        if advisor not in advisors:
            advisors.append(advisor)
        for family in (parts[1], "all"):
            cell = counts.setdefault(family, {}).setdefault(advisor, [0, 0])
            cell[0] += summary.successes
            cell[1] += summary.trials
    if not counts:
        return ""
    counts["all"] = counts.pop("all")  # the total last
    lines = ["| family | " + " | ".join(advisors) + " |", "|---|" + "---|" * len(advisors)]
    for family, row in counts.items():
        cells = [f"{row[a][0]}/{row[a][1]}" if a in row else "" for a in advisors]
        lines.append(f"| {family} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# Beside the sweep: where the paper's VLMs answered, and the anchor's figure (arXiv 2606.20458).
PAPER_VLM_LATENCY_S = (5.9, 7.8)
ANCHOR = (5.0, 0.8, "Slow Brain, Fast Planner: > 80 % at 5 s")


def plot_latency_sweep(
    path: Path, sweep: Sequence[tuple[str, float, Summary]], ylabel: str
) -> None:
    """Success (95 % CI) and the successes' mean time against latency, one line per series
    (points: series, latency, summary), the paper's VLM latencies shaded and the anchor's
    figure marked."""
    plt = _pyplot()
    figure, (success, timing) = plt.subplots(1, 2, figsize=(11, 4))
    for series in sorted({name for name, _, _ in sweep}):
        points = sorted(
            ((latency, summary) for name, latency, summary in sweep if name == series),
            key=lambda point: point[0],
        )
        latencies = [latency for latency, _ in points]
        rates, errors = _rates_and_error_bars([summary for _, summary in points])
        success.errorbar(latencies, rates, yerr=errors, marker="o", capsize=3, label=series)
        timed = [(latency, s.mean_time_s) for latency, s in points if s.mean_time_s is not None]
        timing.plot([t[0] for t in timed], [t[1] for t in timed], marker="o", label=series)
    for axes in (success, timing):
        axes.axvspan(*PAPER_VLM_LATENCY_S, color="grey", alpha=0.15, label="the paper's VLMs")
        axes.set_xlabel("advisor latency (simulation s)")
        axes.grid(alpha=0.3)
    success.scatter([ANCHOR[0]], [ANCHOR[1]], marker="v", color="black", label=ANCHOR[2])
    success.set_ylabel(ylabel)
    success.set_ylim(0, 1.05)
    success.legend(fontsize=7)
    timing.set_ylabel("mean time to goal of the successes (s)")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _series(batch: Batch) -> str:
    """A sweep's line: the batch's name without its scenario and latency ("oracle tuned")."""
    words = batch.name.split()
    if "latency" in words:
        at = words.index("latency")
        del words[at : at + 2]
    return " ".join(word for word in words if word != batch.settings.scenario)


def plot_settings(path: Path, pairs: Sequence[tuple[Batch, Summary]]) -> None:
    """One bar per batch: success rate with its 95 % interval, the mean time written beside."""
    plt = _pyplot()
    names = [batch.name.split() for batch, _ in pairs]
    columns = zip(*names, strict=False)  # stops at the shortest name
    shared = sum(1 for _ in itertools.takewhile(lambda column: len(set(column)) == 1, columns))
    shared = min(shared, min(len(words) for words in names) - 1)  # every label keeps a word
    prefix = " ".join(names[0][:shared])
    labels = [" ".join(words[shared:]) for words in names]
    rates, errors = _rates_and_error_bars([summary for _, summary in pairs])
    figure, axes = plt.subplots(figsize=(7, 0.4 * len(pairs) + 1.2))
    rows = range(len(pairs))
    axes.barh(rows, rates, xerr=errors, capsize=3, color="tab:blue", alpha=0.8)
    for row, (_, summary) in zip(rows, pairs, strict=True):
        if summary.mean_time_s is not None:
            axes.text(1.04, row, f"{summary.mean_time_s:.1f} s", va="center", fontsize=8)
    axes.set_yticks(list(rows), labels, fontsize=8)
    axes.invert_yaxis()
    axes.set_xlim(0, 1.2)
    axes.set_xlabel("success rate (95 % CI); right: mean time of the successes")
    axes.set_title(prefix or "settings", fontsize=9)
    axes.grid(axis="x", alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _pyplot() -> Any:
    """matplotlib's pyplot on the file-only backend (no display on a server)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _rates_and_error_bars(summaries: Sequence[Summary]) -> tuple[list[float], list[list[float]]]:
    """Success rates and their 95 % intervals as matplotlib's (below, above) error bars."""
    rates = [summary.success_rate for summary in summaries]
    below = [rate - summary.ci95[0] for rate, summary in zip(rates, summaries, strict=True)]
    above = [summary.ci95[1] - rate for rate, summary in zip(rates, summaries, strict=True)]
    return rates, [below, above]
