"""Free-space analysis of one frame: the five chain-of-thought steps done geometrically.

1. Obstacles: the floor is segmented by its colour (one or two looks from the bottom rows:
   brightness ratio and brightness-free chromaticity, so dim light does not matter), grout
   lines closed over; per image column the free floor seen from the bottom ends at some row,
   the free-space boundary. Walls and baseboards are darker than the floor, obstacles are
   coloured (or grey and darker): both end the floor.
2. Position: with the camera's height, pitch and field of view (defaults: the simulator's
   camera; the pitch checked against the walls' vanishing point), each boundary point is a
   point on the floor. The two walls are parallel lines along
   the heading through the most boundary points with no floor beyond them (RANSAC, then a joint
   fit with one shared direction); that gives the hallway frame: distance along the hallway
   from the camera and lateral offset from its centre line (left positive). Boundary points
   well inside the walls are obstacle fronts; runs of such columns are obstacles, each with its
   nearest distance and lateral extent in metres.
3. Free space: obstacles closer than `group_gap_m` along the hallway form a group (the
   oracle's rule); a group blocks when a member reaches into +-`corridor_half_m` of the centre
   line. The free gaps are the intervals between the walls and the members. Floor the camera
   cannot see at the group's distance (outside the field of view) does not count as free.
   Something spanning the hallway at the far end of the walls is the end wall, not a group.
4. Which is larger: the widest gap left of the blocking members against the widest right of
   them, for the first blocking group within `lookahead_m` of the car's front.
5. LEFT or RIGHT for the wider gap (near ties go RIGHT, as the simulator's oracle does);
   MIDDLE when nothing blocks within the look-ahead. The confidence grows with the difference.
   A side holds until the car is past its group: the group's far side (its depth guessed from
   its width), the car's length and a margin. The next blocking group within
   `then_lookahead_m` (the oracle's 6 m horizon), judged the same way, is the answer's next
   decision (so a slow answer about both saves the car a wait at the second).

The camera defaults are the simulator's (90 degree horizontal FOV, 0.18 m high, 6 degrees
down, 0.025 m behind the front bumper); a real car sets its own in `Params`.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from typing import NamedTuple

import cv2
import numpy as np

from shared import Command


@dataclasses.dataclass(frozen=True, slots=True)
class Params:
    fov_deg: float = 90.0  # horizontal field of view (the simulator's camera by default)
    camera_height_m: float = 0.18
    camera_pitch_down_deg: float = 6.0
    camera_behind_front_m: float = 0.025  # from the camera to the car's front
    # Where the floor's edge lies below the boundary row, in pixels: calibrated on the
    # simulator's frames against ground truth (the renderer's pixel convention, JPEG blur).
    row_offset_px: float = 0.5
    hallway_width_m: float = 2.4  # assumed where only one wall is seen
    hallway_width_max_m: float = 3.2  # ... and the widest it may be there
    max_range_m: float = 8.0
    wall_margin_m: float = 0.1  # boundary points this far inside a wall are obstacles
    corridor_half_m: float = 0.2  # the car's path: +-0.2 m of the centre line
    lookahead_m: float = 4.0  # from the car's front
    then_lookahead_m: float = 6.0  # ... and for the next decision (the oracle's horizon)
    car_length_m: float = 0.35  # how far past a group's far edge its front goes before it is passed
    passed_margin_m: float = 0.3  # ... and this much more: a group's depth is only a guess
    group_gap_m: float = 0.6
    tie_margin_m: float = 0.15  # a left gap must be this much wider to beat the right
    floor_light_min: float = 0.84  # darker than this (relative to the floor) is not floor
    floor_chroma_tol: float = 0.035  # chromaticity distance from the floor's
    min_blob_cols: int = 3
    min_blob_rows: int = 3  # an obstacle rises at least this many rows above the floor
    # The pitch is taken from the hallway's vanishing point where the frame shows it, within
    # this many degrees of the pitch given: a phone's mount is rarely at the angle typed in.
    pitch_search_deg: float = 6.0
    # One frame's estimate this close to the given pitch keeps the given one (the estimate's
    # own error on frames with an obstacle); a calibration over many frames is used as it is.
    pitch_trusted_deg: float = 2.5


@dataclasses.dataclass(frozen=True, slots=True)
class Blob:
    """One obstacle front in the hallway frame (y left of the centre line, metres)."""

    y_lo_m: float
    y_hi_m: float
    ahead_m: float  # from the car's front to its nearest point, along the hallway
    first_column: int


@dataclasses.dataclass(frozen=True, slots=True)
class Analysis:
    command: Command | None
    confidence: float
    reason: str | None
    blobs: tuple[Blob, ...] = ()
    left_gap_m: float | None = None
    right_gap_m: float | None = None
    hallway_width_m: float | None = None
    pitch_down_deg: float | None = None  # the camera pitch the floor was measured with
    horizon_pitch_deg: float | None = None  # this frame's own estimate of it, where it has one
    # LEFT / RIGHT: metres from the capture until the car's rear is past the group decided on
    # (the answer's valid_for_m, so a late answer holds through the group it is about)
    holds_for_m: float | None = None
    # the next blocking group, where it is in sight too: its side, and how far that holds
    then_command: Command | None = None
    then_holds_for_m: float | None = None

    def explain(self) -> str:
        if self.command is None:
            return f"no answer: {self.reason}"
        if self.left_gap_m is None or self.right_gap_m is None:
            return f"{len(self.blobs)} obstacle(s), none blocks the middle nearby: MIDDLE"
        then = f"; then {self.then_command.value} past the next group" if self.then_command else ""
        return (
            f"{len(self.blobs)} obstacle(s); the nearest group blocks the middle; free space "
            f"left {self.left_gap_m:.2f} m, right {self.right_gap_m:.2f} m: {self.command.value}"
            + then
        )


def analyse(
    rgb: np.ndarray, params: Params = Params(), pitch_down_deg: float | None = None
) -> Analysis:
    """`pitch_down_deg`: the camera's pitch as calibrated over earlier frames of the same
    camera (`advisor_server.calibration`), used as it is; None: this frame's own estimate,
    where it lies at least `pitch_trusted_deg` off the one given, else the one given."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or min(rgb.shape[:2]) < 16:
        return Analysis(None, 0.0, "bad_image")
    height, width = rgb.shape[:2]
    not_floor, strong, baseboard = non_floor_mask(rgb, params)
    boundary, rise = free_space_boundary(not_floor)
    solid = _near_boundary(strong, boundary)
    wallish = _near_boundary(baseboard, boundary)
    estimate = horizon_pitch_deg(boundary, width, height, params)
    if (
        pitch_down_deg is None
        and estimate is not None
        and abs(estimate - params.camera_pitch_down_deg) >= params.pitch_trusted_deg
    ):
        pitch_down_deg = estimate
    if pitch_down_deg is not None:
        params = dataclasses.replace(params, camera_pitch_down_deg=pitch_down_deg)
    ground = GroundCamera(width, height, params)
    forward, left, seen = ground.project(boundary)
    at_bottom = boundary >= height - 1
    hallway = fit_hallway(forward, left, seen & ~at_bottom, wallish, params)
    if hallway is None:  # no wall in sight: assume the car is centred and along the hallway
        half = params.hallway_width_m / 2
        spread = (params.hallway_width_max_m - params.hallway_width_m) / 2
        hallway = Hallway(0.0, half, -half, params.max_range_m, 0, (-spread, spread))
    blobs = find_blobs(forward, left, seen, np.where(solid, rise, 0), hallway, params)
    return dataclasses.replace(
        decide(blobs, hallway, ground, params),
        pitch_down_deg=params.camera_pitch_down_deg,
        horizon_pitch_deg=estimate,
    )


@dataclasses.dataclass(frozen=True, slots=True)
class GroundCamera:
    """Pinhole camera over a flat floor: image column and row to a point on the floor."""

    width: int
    height: int
    params: Params

    @property
    def focal_px(self) -> float:
        return (self.width / 2) / math.tan(math.radians(self.params.fov_deg) / 2)

    def project(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward_m, left_m, valid) of the floor point seen at `rows[column]`."""
        p = self.params
        focal_px = self.focal_px
        x = (np.arange(self.width) + 0.5 - self.width / 2) / focal_px
        rows = np.minimum(rows, self.height - 1) + p.row_offset_px
        y = (rows + 0.5 - self.height / 2) / focal_px
        pitch = math.radians(p.camera_pitch_down_deg)
        down = y * math.cos(pitch) + math.sin(pitch)
        valid = down > 1e-3
        scale = np.where(valid, p.camera_height_m / np.maximum(down, 1e-3), np.inf)
        forward = scale * (math.cos(pitch) - y * math.sin(pitch))
        return forward, -scale * x, valid & (forward < p.max_range_m)

    def edge_angles(self) -> tuple[float, float]:
        """Bearing (left positive, radians) of the image's left and right edge columns."""
        half = math.atan((self.width / 2 - 1) / self.focal_px)
        return half, -half


# ---- step 1: the floor and the free-space boundary ------------------------------------------


def non_floor_mask(rgb: np.ndarray, params: Params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boolean masks of pixels that are not free floor, of those that are clearly not
    (another colour, or much darker: obstacles, baseboards; not grout or shading), and of
    baseboard-dark grey pixels (where a wall meets the floor).

    Floor: about as bright as one of the floor's looks or brighter (glare), with its
    chromaticity. A floor has one look or two (a checker's squares, light and dark tiles),
    each taken from the bottom rows. Walls and baseboards are darker, obstacles differ in
    chromaticity. Grout lines (thin and darker) are closed over; specks of one or two pixels
    are dropped.
    """
    red, green, blue = (c.astype(np.float32) for c in cv2.split(np.ascontiguousarray(rgb)))
    total = red + green + blue + 3.0
    light = total / 3.0
    chroma_r = red / total
    chroma_b = blue / total
    height = rgb.shape[0]
    band = slice(height - max(4, height // 8), height)
    looks = _floor_looks(chroma_r[band], chroma_b[band], light[band], rgb[band])
    floor = np.zeros(rgb.shape[:2], bool)
    grout = np.zeros_like(floor)
    floor_grey = np.zeros_like(floor)
    for ref_r, ref_b, ref_light in looks:
        chroma = np.hypot(chroma_r - ref_r, chroma_b - ref_b)
        floor_colour = chroma < params.floor_chroma_tol
        floor |= (light > params.floor_light_min * ref_light) & floor_colour
        # Grout: thin, darker lines of the floor's hue. Closing fills them (and only them:
        # the fill is limited to darker floor-hued pixels, never an obstacle's colour).
        grout |= floor_colour & (light > GROUT_LIGHT_MIN * ref_light)
        floor_grey |= chroma < 2 * params.floor_chroma_tol
    darkest = min(look[2] for look in looks)
    closed = cv2.morphologyEx(floor.astype(np.uint8), cv2.MORPH_CLOSE, _GROUT_CLOSE)
    filled = (floor | (closed.astype(bool) & grout)).astype(np.uint8)
    smooth = cv2.morphologyEx(filled, cv2.MORPH_CLOSE, _SQUARE3)
    not_floor = cv2.morphologyEx(1 - smooth, cv2.MORPH_OPEN, _SQUARE3).astype(bool)
    strong = not_floor & ~grout
    baseboard = (light < BASEBOARD_LIGHT_MAX * darkest) & floor_grey
    return not_floor, strong, baseboard


GROUT_LIGHT_MIN = 0.4
BASEBOARD_LIGHT_MAX = 0.45
_GROUT_CLOSE = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (11, 11))
_SQUARE3 = np.ones((3, 3), np.uint8)
TWO_LOOKS_RATIO = 1.25  # a floor's two looks differ at least this much in brightness
TWO_LOOKS_MIN_SHARE = 0.15  # ... and each covers this share of the bottom rows


def _floor_looks(
    chroma_r: np.ndarray, chroma_b: np.ndarray, light: np.ndarray, img: np.ndarray
) -> list[tuple[float, float, float]]:
    """The floor's looks in the bottom band: (chromaticity r, b, brightness) of its
    low-saturation pixels (a close obstacle there is strongly coloured and left out; every
    other pixel is enough), one look, or two where the pixels split into a darker and a
    lighter part (Otsu on log brightness) each large enough."""
    sub = (slice(None, None, 2), slice(None, None, 2))
    saturation = cv2.cvtColor(np.ascontiguousarray(img[sub]), cv2.COLOR_RGB2HSV)[..., 1]
    pick = saturation < 90  # of 255
    if pick.sum() < 0.1 * pick.size:
        pick = np.ones_like(pick)
    r, b, lum = chroma_r[sub][pick], chroma_b[sub][pick], np.maximum(light[sub][pick], 1.0)

    def look(part: np.ndarray) -> tuple[float, float, float]:
        return float(np.median(r[part])), float(np.median(b[part])), float(np.median(lum[part]))

    everything = np.ones(len(lum), bool)
    log_light = np.log(lum)
    lo, hi = np.percentile(log_light, (2, 98))
    if hi - lo < math.log(TWO_LOOKS_RATIO):
        return [look(everything)]
    scaled = np.clip((log_light - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8)
    threshold, _ = cv2.threshold(scaled.reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    dark = scaled <= threshold
    share = float(dark.mean())
    if min(share, 1 - share) < TWO_LOOKS_MIN_SHARE:
        return [look(everything)]
    looks = [look(dark), look(~dark)]
    if looks[1][2] < TWO_LOOKS_RATIO * looks[0][2]:
        return [look(everything)]
    return looks


def free_space_boundary(not_floor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column, the row just above the free floor seen from the bottom (float, (width,)),
    and how many non-floor rows rise from there (an obstacle's or wall's height in rows).

    The floor at the bottom may be missing in a column (a close obstacle); then the boundary
    is the bottom row itself.
    """
    height, _ = not_floor.shape
    flipped = not_floor[::-1]  # bottom row first
    first_gap = np.where(flipped.any(axis=0), flipped.argmax(axis=0), height)
    # Rows of non-floor from the boundary up: the first floor row above it.
    above = np.arange(height)[:, None] >= first_gap[None, :]
    floor_again = above & ~flipped
    end = np.where(floor_again.any(axis=0), floor_again.argmax(axis=0), height)
    rise = (end - first_gap).astype(np.int64)
    # Between the last floor row and the first non-floor row.
    boundary = np.clip(height - first_gap - 0.5, 0.0, height - 1.0).astype(np.float64)
    return boundary, rise


def _near_boundary(mask: np.ndarray, boundary: np.ndarray) -> np.ndarray:
    """Per column: whether `mask` has a pixel within a few rows above the boundary."""
    lowest = np.floor(boundary + 0.5).astype(np.int64)
    columns = np.arange(mask.shape[1])
    result: np.ndarray = np.zeros(mask.shape[1], bool)
    for k in range(4):
        result |= mask[np.maximum(lowest - k, 0), columns]
    return result


# ---- step 2a: the camera's pitch from the vanishing point -----------------------------------

EDGE_TRIALS = 200
EDGE_TOL_PX = 1.5
EDGE_MIN_SHARE = 0.2  # of the frame's columns on the line: a wall's foot, not an obstacle's
EDGE_SLOPES = (0.08, 3.0)  # |rows per column| of a wall's foot seen from inside the hallway


def horizon_pitch_deg(
    boundary: np.ndarray, width: int, height: int, params: Params
) -> float | None:
    """The pitch (degrees down) at which the two walls' feet meet on the horizon: each is a
    straight boundary line in its half of the frame (RANSAC), the left one rising to the
    right and the right one to the left; their crossing, the vanishing point, lies on the
    horizon. None where either line is missing, the crossing is far off centre (the car is
    turned, or the lines are something else), or the pitch is further than `pitch_search_deg`
    from the one given."""
    columns = np.arange(width, dtype=np.float64) + 0.5
    usable = (boundary > 2) & (boundary < height - 2)
    rng = np.random.default_rng(0)  # deterministic: the same frame, the same answer
    least = max(8, round(EDGE_MIN_SHARE * width))
    left = _edge_line(columns, boundary, usable & (columns < width / 2), -1.0, least, rng)
    right = _edge_line(columns, boundary, usable & (columns >= width / 2), 1.0, least, rng)
    if left is None or right is None:
        return None
    (slope_l, row0_l), (slope_r, row0_r) = left, right
    column = (row0_r - row0_l) / (slope_l - slope_r)
    if not 0.2 * width < column < 0.8 * width:
        return None
    row = slope_l * column + row0_l + 0.5 + params.row_offset_px
    focal_px = (width / 2) / math.tan(math.radians(params.fov_deg) / 2)
    pitch = math.degrees(math.atan((height / 2 - row) / focal_px))
    return pitch if abs(pitch - params.camera_pitch_down_deg) <= params.pitch_search_deg else None


def _edge_line(
    columns: np.ndarray,
    rows: np.ndarray,
    pick: np.ndarray,
    sign: float,
    least: int,
    rng: np.random.Generator,
) -> tuple[float, float] | None:
    """(slope, row at column 0) of the best supported line through the picked boundary
    points whose slope has `sign`, refitted to its inliers; None with fewer than `least`."""
    x, y = columns[pick], rows[pick]
    if len(x) < least:
        return None
    slopes, offsets = _candidate_lines(
        x,
        y,
        EDGE_TRIALS,
        20.0,
        lambda a: (sign * a > EDGE_SLOPES[0]) & (sign * a < EDGE_SLOPES[1]),
        rng,
    )
    if len(slopes) == 0:
        return None
    inliers = np.abs(y[None, :] - (slopes[:, None] * x[None, :] + offsets[:, None])) < EDGE_TOL_PX
    best = int(np.argmax(inliers.sum(axis=1)))
    if inliers[best].sum() < least:
        return None
    slope, offset = np.polyfit(x[inliers[best]], y[inliers[best]], 1)
    return float(slope), float(offset)


def _candidate_lines(
    x: np.ndarray,
    y: np.ndarray,
    trials: int,
    min_dx: float,
    slope_ok: Callable[[np.ndarray], np.ndarray],
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """RANSAC's candidates: (slopes, offsets) of y = slope * x + offset through random pairs
    of points at least `min_dx` apart whose slope passes `slope_ok`."""
    pairs = rng.integers(0, len(x), size=(trials, 2))
    dx = x[pairs[:, 1]] - x[pairs[:, 0]]
    ok = np.abs(dx) > min_dx
    pairs, dx = pairs[ok], dx[ok]
    slopes = (y[pairs[:, 1]] - y[pairs[:, 0]]) / dx
    ok = slope_ok(slopes)
    pairs, slopes = pairs[ok], slopes[ok]
    return slopes, y[pairs[:, 0]] - slopes * x[pairs[:, 0]]


# ---- step 2: the hallway frame ---------------------------------------------------------------


@dataclasses.dataclass(frozen=True, slots=True)
class Hallway:
    """The hallway in the camera's floor frame: its direction and the walls' offsets."""

    heading_rad: float  # the hallway's direction, left of the camera's heading positive
    left_m: float  # the left wall's lateral offset from the camera (along the hallway frame)
    right_m: float
    far_m: float  # how far along the hallway the walls are seen
    walls_seen: int
    center_spread_m: tuple[float, float] = (0.0, 0.0)  # one wall unseen: where else the centre
    # line may be, relative to center_m (the unseen wall anywhere up to the widest hallway)

    @property
    def center_m(self) -> float:
        return (self.left_m + self.right_m) / 2

    @property
    def width_m(self) -> float:
        return self.left_m - self.right_m

    def to_hallway(self, forward: np.ndarray, left: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera floor frame to (along, lateral-from-camera) in the hallway frame."""
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        return forward * c + left * s, -forward * s + left * c


RANSAC_TRIALS = 300
RANSAC_TOL_M = 0.04
MAX_WALL_SLOPE = 0.7  # the car may be turned up to ~35 degrees from the hallway
WALL_BIN_M = 0.2  # a wall line's support: how many such lengths along it have points on it
MIN_WALL_BINS = 5  # 1 m: longer than any obstacle's front
MIN_SECOND_WALL_BINS = 3  # parallel to the first, beside it
BEYOND_COST = 1.0  # per boundary point seen beyond a candidate wall (floor behind a wall)


def _support(inliers: np.ndarray, beyond: np.ndarray, bins: np.ndarray) -> np.ndarray:
    """Per candidate line: lengths along it that carry inliers, less floor seen beyond it.
    Counting lengths, not points, keeps an obstacle's front (many columns, little length) from
    passing for a wall."""
    order = np.argsort(bins, kind="stable")
    sorted_bins = bins[order]
    starts = np.flatnonzero(np.r_[True, sorted_bins[1:] != sorted_bins[:-1]])
    covered = np.logical_or.reduceat(inliers[:, order], starts, axis=1).sum(axis=1)
    result: np.ndarray = covered - BEYOND_COST * beyond.sum(axis=1)
    return result


def fit_hallway(
    forward: np.ndarray,
    left: np.ndarray,
    usable: np.ndarray,
    wallish: np.ndarray,
    params: Params,
) -> Hallway | None:
    """The two walls: the best supported line nearly along the heading (RANSAC, no floor
    beyond it), then the best supported parallel line on the other side; one shared direction
    fitted to both."""
    pick = usable & (forward > 0.25)
    f, y, wall_px = forward[pick], left[pick], wallish[pick]
    if len(f) < 2 * MIN_WALL_BINS:
        return None
    bins = np.minimum(f / WALL_BIN_M, 1000).astype(np.int64)
    rng = np.random.default_rng(0)  # deterministic: the same frame, the same answer
    tol = RANSAC_TOL_M * (1 + f / 3)
    slopes, offsets = _candidate_lines(
        f, y, RANSAC_TRIALS, 0.3, lambda a: np.abs(a) < MAX_WALL_SLOPE, rng
    )
    if len(slopes) == 0:
        return None
    residual = y[None, :] - (slopes[:, None] * f[None, :] + offsets[:, None])
    side = np.sign(offsets)[:, None]
    inliers = np.abs(residual) < tol[None, :]
    beyond = side * residual > 3 * tol[None, :]
    score = _support(inliers & wall_px[None, :], beyond, bins)
    best = int(np.argmax(score))
    if score[best] < MIN_WALL_BINS or offsets[best] == 0:
        return None
    in_a = inliers[best]
    slope, offset_a = np.polyfit(f[in_a], y[in_a], 1)
    side_a = 1.0 if offset_a > 0 else -1.0
    in_a = np.abs(y - (slope * f + offset_a)) < tol
    # The other wall: parallel, on the other side, at a plausible width.
    o = y - slope * f
    cos_h = 1 / math.sqrt(1 + slope**2)
    sep = side_a * (offset_a - o) * cos_h
    cand = np.flatnonzero((sep > 1.0) & (sep < 5.0) & (side_a * o < 0))
    in_b = None
    if len(cand) >= MIN_WALL_BINS:
        oc = o[cand]
        close = np.abs(o[None, :] - oc[:, None]) < 1.5 * tol[None, :]
        beyond_b = -side_a * (o[None, :] - oc[:, None]) > 3 * tol[None, :]
        # Lengths along this wall, not along the view; only where the first wall is seen too:
        # a hallway that widens further on must not pair its near wall with a far one.
        along = (f + slope * y) * cos_h
        span = along[in_a]
        overlap = (along > span.min()) & (along < span.max())
        close &= overlap[None, :]
        score_b = _support(
            close & wall_px[None, :], beyond_b, np.maximum(along / WALL_BIN_M, 0).astype(np.int64)
        )
        k = int(np.argmax(score_b))
        if score_b[k] >= MIN_SECOND_WALL_BINS:
            in_b = close[k]
    if in_b is not None and in_a.sum() >= 2 and in_b.sum() >= 2:
        rows = np.concatenate([f[in_a], f[in_b]])
        design = np.zeros((len(rows), 3))
        design[:, 0] = rows
        design[: in_a.sum(), 1] = 1.0
        design[in_a.sum() :, 2] = 1.0
        target = np.concatenate([y[in_a], y[in_b]])
        (slope, offset_a, offset_b), *_ = np.linalg.lstsq(design, target, rcond=None)
        cos_h = 1 / math.sqrt(1 + slope**2)
        wall_a, wall_b = offset_a * cos_h, offset_b * cos_h
        far = float(max(f[in_a].max(), f[in_b].max()))
        seen_walls = 2
    else:
        wall_a = offset_a * cos_h
        # The unseen wall: the assumed width away, or beyond all the floor seen on its side.
        lateral = (y - f * slope) * cos_h
        near = side_a * lateral[f < 2.5]  # far points' lateral errors are larger
        reach = float(np.sort(near)[min(1, len(near) - 1)]) if len(near) else 0.0
        wall_b = side_a * min(side_a * wall_a - params.hallway_width_m, reach - 0.05)
        far = float(f[in_a].max()) if in_a.any() else 0.0
        seen_walls = 1
        widest = side_a * wall_a - params.hallway_width_max_m
        spread = max(0.0, (side_a * wall_b - widest) / 2)
    heading = math.atan(slope)
    left_m, right_m = (wall_a, wall_b) if side_a > 0 else (wall_b, wall_a)
    if left_m - right_m < 0.8:
        return None
    spread_m = (0.0, 0.0) if seen_walls == 2 else ((-spread, 0.0) if side_a > 0 else (0.0, spread))
    return Hallway(heading, float(left_m), float(right_m), far, seen_walls, spread_m)


# ---- step 2b: obstacles ----------------------------------------------------------------------


def find_blobs(
    forward: np.ndarray,
    left: np.ndarray,
    seen: np.ndarray,
    rise: np.ndarray,
    hallway: Hallway,
    params: Params,
) -> list[Blob]:
    """Obstacles: runs of columns whose floor ends well inside the walls."""
    along, lateral = hallway.to_hallway(np.where(seen, forward, 0.0), np.where(seen, left, 0.0))
    margin = params.wall_margin_m
    inside = (lateral < hallway.left_m - margin) & (lateral > hallway.right_m + margin)
    obstacle = seen & inside & (along > 0.0) & (rise >= params.min_blob_rows)
    center = hallway.center_m
    blobs: list[Blob] = []
    edges = np.flatnonzero(np.diff(np.r_[0, obstacle.astype(np.int8), 0]))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        # Split a run where the depth jumps: two obstacles, one behind the other.
        cuts = np.flatnonzero(np.abs(np.diff(along[start:stop])) > 0.25) + 1
        bounds = [start, *(start + cuts), stop]
        for a, b in itertools.pairwise(bounds):
            if b - a < params.min_blob_cols:
                continue
            run_along, run_lat = along[a:b], lateral[a:b]
            blobs.append(
                Blob(
                    float(run_lat.min() - center),
                    float(run_lat.max() - center),
                    float(run_along.min() - params.camera_behind_front_m),
                    int(a),
                )
            )
    return blobs


# ---- steps 3 to 5 ----------------------------------------------------------------------------


def decide(blobs: list[Blob], hallway: Hallway, ground: GroundCamera, params: Params) -> Analysis:
    """The oracle's rule on the obstacles, in metres in the hallway frame: the first blocking
    group decides, and the next one, where it is in sight too, is the answer's next decision."""
    width_m = hallway.width_m
    judged: list[_Verdict] = []
    for group in _groups(blobs, params):
        blockers = _blockers(group, hallway, params)
        if not blockers:
            continue
        if not judged and group[0].ahead_m >= params.lookahead_m:
            break
        if _no_way_past(group, hallway, params):
            break  # the end wall (or something across the whole hallway)
        judged.append(_judge(group, blockers, hallway, ground, params))
        if len(judged) == 2:
            break
    if not judged:
        return Analysis(Command.MIDDLE, 0.5, None, tuple(blobs), None, None, round(width_m, 3))
    first, then = judged[0], judged[1] if len(judged) == 2 else None
    return Analysis(
        first.command, round(first.confidence, 3), None, tuple(blobs), first.left_m,
        first.right_m, round(width_m, 3), holds_for_m=round(first.passed_m, 3),
        then_command=then.command if then else None,
        then_holds_for_m=round(then.passed_m, 3) if then else None,
    )  # fmt: skip


class _Verdict(NamedTuple):
    command: Command
    confidence: float  # the gaps' relative difference
    left_m: float  # the widest gap left of the blocking members
    right_m: float
    passed_m: float  # from the car's front until its rear is past the group


def _groups(blobs: list[Blob], params: Params) -> list[list[Blob]]:
    """The blobs within either look-ahead, nearest first, in groups closer than
    group_gap_m."""
    reach_m = max(params.lookahead_m, params.then_lookahead_m)
    near = sorted((b for b in blobs if b.ahead_m < reach_m), key=lambda b: b.ahead_m)
    groups: list[list[Blob]] = []
    group_far = -math.inf
    for blob in near:
        if groups and blob.ahead_m < group_far + params.group_gap_m:
            groups[-1].append(blob)
            group_far = max(group_far, _far_m(blob))
        else:
            groups.append([blob])
            group_far = _far_m(blob)
    return groups


def _blockers(group: list[Blob], hallway: Hallway, params: Params) -> list[Blob]:
    """The group's members in the car's path (the centre line's possible offsets widened)."""
    c = params.corridor_half_m
    lo_c, hi_c = hallway.center_spread_m[0] - c, hallway.center_spread_m[1] + c
    return [b for b in group if b.y_hi_m > lo_c and b.y_lo_m < hi_c]


def _no_way_past(group: list[Blob], hallway: Hallway, params: Params) -> bool:
    """The end wall, or something across 85 % of the hallway: nothing to pass."""
    half = hallway.width_m / 2
    span = _covered([(b.y_lo_m, b.y_hi_m) for b in group], -half, half)
    end_wall_m = hallway.far_m - params.camera_behind_front_m - 0.4
    return group[0].ahead_m > end_wall_m or span > 0.85 * hallway.width_m


def _judge(
    group: list[Blob], blockers: list[Blob], hallway: Hallway, ground: GroundCamera,
    params: Params,
) -> _Verdict:  # fmt: skip
    """The wider gap beside a blocking group, and how far until it is passed."""
    half = hallway.width_m / 2
    occupied = [(b.y_lo_m, b.y_hi_m) for b in group]
    # Floor outside the field of view at the group's distance does not count as free.
    distance = group[0].ahead_m + params.camera_behind_front_m
    view_lo, view_hi = _view_interval(hallway, ground, distance)
    if view_hi < half:
        occupied.append((view_hi, half))
    if view_lo > -half:
        occupied.append((-half, view_lo))
    gaps = _free_intervals(occupied, -half, half)
    block_lo = min(b.y_lo_m for b in blockers)
    block_hi = max(b.y_hi_m for b in blockers)
    left = max((hi - lo for lo, hi in gaps if lo >= block_hi), default=0.0)
    right = max((hi - lo for lo, hi in gaps if hi <= block_lo), default=0.0)
    command = Command.LEFT if left > right + params.tie_margin_m else Command.RIGHT
    confidence = min(1.0, abs(left - right) / max(left + right, 1e-6))
    passed = max(map(_far_m, group)) + params.car_length_m + params.passed_margin_m
    return _Verdict(command, confidence, left, right, passed)


def _far_m(blob: Blob) -> float:
    """How far ahead a blob's far side is: the camera sees only its front, so its depth is
    taken as its width, within 0.1-0.5 m."""
    return blob.ahead_m + min(max(blob.y_hi_m - blob.y_lo_m, 0.1), 0.5)


def _view_interval(hallway: Hallway, ground: GroundCamera, along_m: float) -> tuple[float, float]:
    """The lateral interval (from the centre line) the camera sees at this distance."""
    left_edge, right_edge = ground.edge_angles()
    center = hallway.center_m
    bounds = []
    for bearing in (right_edge, left_edge):
        angle = bearing - hallway.heading_rad
        if abs(angle) >= math.pi / 2 - 1e-3:
            bounds.append(math.copysign(math.inf, angle))
        else:
            bounds.append(along_m * math.tan(angle) - center)
    return bounds[0], bounds[1]


def _covered(occupied: list[tuple[float, float]], lo_m: float, hi_m: float) -> float:
    free = sum(hi - lo for lo, hi in _free_intervals(occupied, lo_m, hi_m))
    return (hi_m - lo_m) - free


def _free_intervals(
    occupied: list[tuple[float, float]], lo_m: float, hi_m: float
) -> list[tuple[float, float]]:
    gaps, y = [], lo_m
    for a, b in sorted(occupied):
        if a > y:
            gaps.append((y, min(a, hi_m)))
        y = max(y, b)
    if y < hi_m:
        gaps.append((y, hi_m))
    return [(a, b) for a, b in gaps if b > a]
