"""How an advisor's answers to recorded frames compare with the frames' labels.

Agreement counts an answer as right only when it names the label's direction: an answer
without a direction (the model hedged, the parser found none, the server timed out) is a
wrong answer, and is also counted apart, as in the paper's prompt experiment where a prompt
that makes a model refuse is worse, not neutral.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from phone_side.lab.evaluation.stats import wilson_interval
from phone_side.lab.judging.recordings import RecordedFrame
from shared import Command, decode_jpeg

NO_DIRECTION = "none"
ANSWERS = (*(c.value for c in Command), NO_DIRECTION)


@dataclass(frozen=True, slots=True)
class Verdict:
    frame: RecordedFrame
    answer: Command | None  # None: no direction (or no answer within the timeout)
    latency_s: float | None  # wall time from sending to the answer; None: timed out
    reasoning: str | None = None

    @property
    def right(self) -> bool:
        return self.answer is self.frame.label


@dataclass
class Score:
    advisor: str
    verdicts: list[Verdict] = field(default_factory=list)

    @property
    def judged(self) -> int:
        return len(self.verdicts)

    @property
    def agreed(self) -> int:
        return sum(v.right for v in self.verdicts)

    @property
    def no_direction(self) -> int:
        return sum(v.answer is None for v in self.verdicts)

    @property
    def timeouts(self) -> int:
        return sum(v.latency_s is None for v in self.verdicts)

    def confusion(self) -> Counter[tuple[str, str]]:
        """(label, answer) -> frames; the answer is a direction or "none"."""
        return Counter(
            (v.frame.label.value, NO_DIRECTION if v.answer is None else v.answer.value)
            for v in self.verdicts
        )

    def latency_quantiles_s(self) -> tuple[float, float] | None:
        """p50 and p90 of the answers' wall time; None when nothing was answered."""
        times = [v.latency_s for v in self.verdicts if v.latency_s is not None]
        if not times:
            return None
        p50, p90 = np.quantile(times, [0.5, 0.9])
        return float(p50), float(p90)

    def as_dict(self) -> dict[str, object]:
        low, high = wilson_interval(self.agreed, self.judged)
        quantiles = self.latency_quantiles_s()
        return {
            "advisor": self.advisor,
            "frames": self.judged,
            "agreed": self.agreed,
            "agreement": self.agreed / self.judged if self.judged else None,
            "agreement_ci95": [low, high],
            "no_direction": self.no_direction,
            "timeouts": self.timeouts,
            "latency_p50_s": None if quantiles is None else quantiles[0],
            "latency_p90_s": None if quantiles is None else quantiles[1],
            "confusion": {
                f"{label}->{answer}": n for (label, answer), n in self.confusion().items()
            },
        }


def table(scores: list[Score]) -> str:
    """One markdown row per advisor, side by side."""
    lines = [
        "| advisor | frames | agreement | 95 % CI | no direction | timeouts | latency p50/p90 |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in scores:
        low, high = wilson_interval(s.agreed, s.judged)
        share = f"{s.agreed}/{s.judged} ({s.agreed / s.judged:.0%})" if s.judged else "-"
        quantiles = s.latency_quantiles_s()
        latency = "-" if quantiles is None else f"{quantiles[0]:.2f}/{quantiles[1]:.2f} s"
        lines.append(
            f"| {s.advisor} | {s.judged} | {share} | {low:.0%}-{high:.0%} | {s.no_direction} "
            f"| {s.timeouts} | {latency} |"
        )
    return "\n".join(lines)


def by_recording_table(scores: list[Score]) -> str:
    """Agreement per recording (rows) and advisor (columns): where each one fails."""
    names = list(dict.fromkeys(v.frame.recording for s in scores for v in s.verdicts))
    lines = [
        "| recording | " + " | ".join(s.advisor for s in scores) + " |",
        "|---|" + "---|" * len(scores),
    ]
    for name in names:
        cells = []
        for s in scores:
            mine = [v for v in s.verdicts if v.frame.recording == name]
            right = sum(v.right for v in mine)
            cells.append(f"{right}/{len(mine)} ({right / len(mine):.0%})" if mine else "-")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def confusion_table(score: Score) -> str:
    """Rows: the label; columns: the answer (markdown)."""
    counts = score.confusion()
    lines = [
        f"{score.advisor}: label (rows) against answer (columns)",
        "| label | " + " | ".join(ANSWERS) + " |",
        "|---|" + "---|" * len(ANSWERS),
    ]
    for label in Command:
        cells = " | ".join(str(counts[(label.value, answer)]) for answer in ANSWERS)
        lines.append(f"| {label.value} | {cells} |")
    return "\n".join(lines)


def contact_sheet(score: Score, path: Path, *, max_frames: int = 48, width: int = 240) -> int:
    """The frames the advisor got wrong, in a grid with label and answer under each; returns
    how many it shows (none: no file is written)."""
    wrong = [v for v in score.verdicts if not v.right][:max_frames]
    if not wrong:
        return 0
    tiles = [_tile(v, width) for v in wrong]
    columns = min(6, len(tiles))
    rows = math.ceil(len(tiles) / columns)
    tile_w, tile_h = tiles[0].size
    sheet = Image.new("RGB", (columns * tile_w, rows * tile_h), "white")
    for i, tile in enumerate(tiles):
        sheet.paste(tile, ((i % columns) * tile_w, (i // columns) * tile_h))
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path)
    return len(tiles)


def _tile(verdict: Verdict, width: int) -> Image.Image:
    image = Image.fromarray(decode_jpeg(verdict.frame.jpeg))
    height = round(image.height * width / image.width)
    tile = Image.new("RGB", (width, height + 28), "white")
    tile.paste(image.resize((width, height)), (0, 0))
    answer = NO_DIRECTION if verdict.answer is None else verdict.answer.value
    draw = ImageDraw.Draw(tile)
    draw.text((4, height + 2), f"{verdict.frame.recording} #{verdict.frame.index}", fill="black")
    draw.text((4, height + 14), f"label {verdict.frame.label.value}, said {answer}", fill="red")
    return tile
