"""LeRobot's statistics (meta/stats.json and the episodes' stats/ columns), which its training
normalises with: per-dimension stats of the numeric columns, per-channel ones of the images.
Images are counted into per-channel histograms, so the stats are exact without keeping frames.
"""

from __future__ import annotations

from typing import Any

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)


def _quantile_key(q: float) -> str:
    return f"q{round(q * 100):02d}"


def numeric_stats(values: np.ndarray) -> dict[str, Any]:
    """LeRobot's per-dimension stats of an (N, D) or (N,) array: min, max, mean, std, count and
    the quantiles q01..q99, each a list of D values (count: [N])."""
    rows = values.reshape(len(values), -1)
    as_float = rows.astype(np.float64)
    stats: dict[str, Any] = {
        "min": rows.min(axis=0).tolist(),
        "max": rows.max(axis=0).tolist(),
        "mean": as_float.mean(axis=0).tolist(),
        "std": as_float.std(axis=0).tolist(),
        "count": [len(rows)],
    }
    for q in QUANTILES:
        stats[_quantile_key(q)] = np.quantile(as_float, q, axis=0).tolist()
    return stats


def pixel_histogram(image_rgb: np.ndarray) -> np.ndarray:
    """(3, 256) counts of each channel's values."""
    counts: np.ndarray = np.stack(
        [np.bincount(image_rgb[..., c].ravel(), minlength=256) for c in range(3)]
    )
    return counts


def image_stats(histogram: np.ndarray, frames: int) -> dict[str, Any]:
    """LeRobot's per-channel image stats in [0, 1], each shaped (3, 1, 1); count is the number
    of frames, as LeRobot counts sampled images."""
    levels = np.arange(256) / 255.0
    total = histogram.sum(axis=1)
    mean = (histogram * levels).sum(axis=1) / total
    var = (histogram * levels**2).sum(axis=1) / total - mean**2
    cdf = np.cumsum(histogram, axis=1) / total[:, None]
    present = histogram > 0
    per_channel = {
        "min": levels[present.argmax(axis=1)],
        "max": levels[255 - present[:, ::-1].argmax(axis=1)],
        "mean": mean,
        "std": np.sqrt(np.maximum(var, 0.0)),
    }
    for q in QUANTILES:
        index = [int(np.searchsorted(cdf[c], q)) for c in range(3)]
        per_channel[_quantile_key(q)] = levels[np.minimum(index, 255)]
    stats: dict[str, Any] = {k: v.reshape(3, 1, 1).tolist() for k, v in per_channel.items()}
    stats["count"] = [frames]
    return stats
