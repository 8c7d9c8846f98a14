"""Which of a route's frames an episode gets: LeRobot wants frame i at i / fps, our t_ns are
irregular. By default every frame is kept and relabelled at the dataset's median rate; with an
`fps` each route is resampled onto a uniform grid (nearest frame), so image and action stay
paired.
"""

from __future__ import annotations

import numpy as np

from phone_side.car.dataset import Route
from phone_side.lab.lerobot.layout import NS_PER_S, LeRobotFormatError

RATE_TOLERANCE = 0.10  # a route whose median rate is further from the dataset's needs --fps


def _route_rate_hz(route: Route) -> float | None:
    """A route's median frame rate; None with fewer than two frames."""
    t = np.array([f.t_ns for f in route.frames], dtype=np.int64)
    if len(t) < 2:
        return None
    return float(NS_PER_S / np.median(np.diff(t)))


def measured_fps(routes: list[Route]) -> int:
    """The dataset's rate, the median of all frame intervals, as LeRobot's integer fps; refuses
    a dataset whose routes come at clearly different rates (they need resampling)."""
    gaps = [np.diff([f.t_ns for f in r.frames]) for r in routes if len(r.frames) > 1]
    if not gaps:
        raise LeRobotFormatError("no route has two frames to measure a rate from; pass --fps N")
    fps = max(1, round(NS_PER_S / float(np.median(np.concatenate(gaps)))))
    for route in routes:
        rate = _route_rate_hz(route)
        if rate is not None and abs(rate - fps) > RATE_TOLERANCE * fps:
            raise LeRobotFormatError(
                f"{route.dir}: frames come at {rate:.1f} Hz, the dataset's median is {fps} Hz; "
                "pass --fps N to resample every route to one rate"
            )
    return fps


def resample_plan(t_ns: np.ndarray, fps: int) -> np.ndarray:
    """Indices of the frames nearest to a uniform `fps` grid from a route's first frame to its
    last (earlier frame on a tie); frames repeat or drop."""
    if len(t_ns) == 1:
        return np.zeros(1, dtype=np.int64)
    count = int((t_ns[-1] - t_ns[0]) * fps // NS_PER_S) + 1
    grid = t_ns[0] + (np.arange(count, dtype=np.int64) * NS_PER_S) // fps
    right = np.clip(np.searchsorted(t_ns, grid), 1, len(t_ns) - 1)
    left = right - 1
    plan: np.ndarray = np.where(t_ns[right] - grid < grid - t_ns[left], right, left)
    return plan.astype(np.int64)


def frame_plan(route: Route, fps: int | None) -> np.ndarray:
    """The route's frame indices, one per episode row: all of them, or resampled to `fps`."""
    if fps is None:
        return np.arange(len(route.frames), dtype=np.int64)
    return resample_plan(np.array([f.t_ns for f in route.frames], np.int64), fps)
