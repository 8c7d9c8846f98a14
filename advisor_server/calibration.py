"""The camera's pitch, calibrated over a car's frames.

A phone sits on its mount at some angle the car can only guess (`--camera-pitch`), and at a
camera 0.18 m above the floor a degree of pitch moves an obstacle 2.7 m ahead by half a metre
to a metre. One frame's vanishing point gives the pitch only now and then (both walls' feet in
sight) and then with an error of about 2.5 degrees where an obstacle hides part of a wall, so
`freespace` trusts it only when it is far off the pitch given. The mount does not move from
frame to frame, so the median of the estimates of many frames of one camera is much steadier
than any one of them: on 16 of the generalization suite's val scenes (two of each family,
true pitches 3 to 11 degrees) it lay within 0.35 degrees of the truth in each of the 15 where
any frame gave an estimate. Frames in a row show one view, so their errors repeat: the
first five of a backlit zigzag drive lay 1.2-3.5 degrees where the mount was at 6 (the glare
of the window ahead fills the far end; not traced further). So the median is used only where
most estimates agree (the middle half within `MAX_SPREAD_DEG`); else each frame decides
alone, as it does for a remounted phone until its new estimates outnumber the old three to
one.
"""

from __future__ import annotations

import collections
import statistics
from collections.abc import Hashable

MIN_ESTIMATES = 5  # fewer, and a frame's own estimate decides as before
KEPT_ESTIMATES = 100  # the newest per camera: a remounted phone is followed within these
MAX_SPREAD_DEG = 1.0  # of the middle half (a frame's own error on obstacles: about 2.5)
KEPT_CAMERAS = 256  # the cameras remembered, the least recently seen forgotten first


class PitchCalibration:
    """The median of the newest pitch estimates per camera (a key: the vehicle and the mount
    it says it has), once there are enough of them and they agree."""

    def __init__(self) -> None:
        self._estimates: collections.OrderedDict[Hashable, collections.deque[float]] = (
            collections.OrderedDict()
        )

    def add(self, camera: Hashable, pitch_down_deg: float | None) -> None:
        """Note one frame's own estimate (None: the frame gave none)."""
        if pitch_down_deg is None:
            return
        estimates = self._estimates.get(camera)
        if estimates is None:
            estimates = self._estimates[camera] = collections.deque(maxlen=KEPT_ESTIMATES)
            while len(self._estimates) > KEPT_CAMERAS:
                self._estimates.popitem(last=False)
        self._estimates.move_to_end(camera)
        estimates.append(pitch_down_deg)

    def pitch_down_deg(self, camera: Hashable) -> float | None:
        """The calibrated pitch; None while fewer than MIN_ESTIMATES frames gave one or the
        middle half of them spreads over more than MAX_SPREAD_DEG."""
        estimates = self._estimates.get(camera)
        if estimates is None or len(estimates) < MIN_ESTIMATES:
            return None
        quartiles = statistics.quantiles(estimates, n=4, method="inclusive")
        if quartiles[2] - quartiles[0] > MAX_SPREAD_DEG:
            return None
        return statistics.median(estimates)
