"""Free-space analysis of one frame: the five chain-of-thought steps done geometrically.

1. Floor: pixels whose colour matches the floor just in front of the car (bottom rows), grout
   lines closed over, cut at baseboards. Per column, the free floor ends at some row: the
   free-space boundary.
2. Ground plane: with the camera's height, pitch and field of view, each boundary point is a
   point on the floor (forward, left) in metres in the car's frame.
3. Walls: on each side, a line nearly along the heading through the most boundary points with
   no floor seen beyond it (RANSAC). Boundary points well inside both walls are obstacles; a
   run of such columns is one obstacle, placed at its nearest depth, and expressed as a span
   u in [0, 1] across the hallway (0 = left wall).
4. The nearest obstacle group that blocks the middle corridor: the free gaps between the walls
   and its members, left and right of the blocking ones.
5. LEFT or RIGHT for the wider gap (near ties go RIGHT, as the simulator's oracle does);
   MIDDLE when nothing blocks within the look-ahead.

The camera defaults are the simulator's (90 degree horizontal FOV, 0.18 m high, 6 degrees
down); a real car sets its own in `Params`.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from shared import Command


@dataclasses.dataclass(frozen=True, slots=True)
class Params:
    fov_deg: float = 90.0  # horizontal field of view (the simulator's camera by default)
    camera_height_m: float = 0.18
    camera_pitch_down_deg: float = 6.0
    max_range_m: float = 8.0
    wall_margin_m: float = 0.08
    corridor_half_u: float = 0.08  # the car's path: +-0.2 m of a 2.4 m hallway
    lookahead_m: float = 4.0
    group_gap_m: float = 0.6
    tie_margin_u: float = 0.06  # a left gap must be this much wider to beat the right
    floor_chroma_tol: float = 6.0  # Lab a/b distance from the floor colour
    floor_light_tol: float = 0.25  # Lab L, relative to the floor's
    baseboard_ratio: float = 0.4  # darker than this (relative to the floor) is a baseboard
    min_blob_cols: int = 3


@dataclasses.dataclass(frozen=True, slots=True)
class Blob:
    u_lo: float
    u_hi: float
    depth_m: float
    first_column: int


@dataclasses.dataclass(frozen=True, slots=True)
class Analysis:
    command: Command | None
    confidence: float
    reason: str | None
    blobs: tuple[Blob, ...] = ()
    left_gap_u: float | None = None
    right_gap_u: float | None = None

    def explain(self) -> str:
        if self.command is None:
            return f"no answer: {self.reason}"
        if self.left_gap_u is None or self.right_gap_u is None:
            return f"{len(self.blobs)} obstacle(s), none blocks the middle nearby: MIDDLE"
        return (
            f"{len(self.blobs)} obstacle(s); the nearest group blocks the middle; free space "
            f"left {self.left_gap_u:.2f}, right {self.right_gap_u:.2f} of the hallway width: "
            f"{self.command.value}"
        )


def analyse(rgb: np.ndarray, params: Params = Params()) -> Analysis:
    height, width = rgb.shape[:2]
    boundary = free_space_boundary(floor_mask(rgb, params))
    ground = GroundCamera(width, height, params)
    forward_m, left_m, seen = ground.project(boundary)
    walls = fit_walls_bev(forward_m[seen], left_m[seen])
    if walls is None:
        return Analysis(None, 0.0, "no_walls")
    blobs = find_blobs_bev(forward_m, left_m, seen, boundary >= height - 1, walls, params)
    return decide(blobs, params)


@dataclasses.dataclass(frozen=True, slots=True)
class GroundCamera:
    """Pinhole camera over a flat floor: image column and row to a point on the floor."""

    width: int
    height: int
    params: Params

    def project(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward_m, left_m, valid) of the floor point seen at `rows[column]`."""
        p = self.params
        focal_px = (self.width / 2) / math.tan(math.radians(p.fov_deg) / 2)
        x = (np.arange(self.width) + 0.5 - self.width / 2) / focal_px
        y = (np.minimum(rows, self.height - 1) + 0.5 - self.height / 2) / focal_px
        pitch = math.radians(p.camera_pitch_down_deg)
        down = y * math.cos(pitch) + math.sin(pitch)
        valid = down > 1e-3
        scale = np.where(valid, p.camera_height_m / np.maximum(down, 1e-3), np.inf)
        forward = scale * (math.cos(pitch) - y * math.sin(pitch))
        return forward, -scale * x, valid & (forward < p.max_range_m)


Wall = tuple[float, float]  # left_m = slope * forward_m + offset, in the car's frame


def _ransac_wall(
    forward: np.ndarray, left: np.ndarray, rng: np.random.Generator, side: float
) -> Wall | None:
    """The wall on one side (side +1 left, -1 right): a line nearly along the heading through
    the most floor-boundary points, with no floor seen beyond it."""
    pick = side * left > 0.2
    forward, left = forward[pick], left[pick]
    if len(forward) < 8:
        return None
    pairs = rng.integers(0, len(forward), size=(RANSAC_TRIALS, 2))
    dz = forward[pairs[:, 1]] - forward[pairs[:, 0]]
    ok = np.abs(dz) > 0.2
    pairs, dz = pairs[ok], dz[ok]
    slopes = (left[pairs[:, 1]] - left[pairs[:, 0]]) / dz
    ok = np.abs(slopes) < MAX_WALL_SLOPE
    pairs, slopes = pairs[ok], slopes[ok]
    if len(slopes) == 0:
        return None
    offsets = left[pairs[:, 0]] - slopes * forward[pairs[:, 0]]
    residual = left[None, :] - (slopes[:, None] * forward[None, :] + offsets[:, None])
    tolerance = RANSAC_TOL_M * (1 + forward[None, :] / 3)
    inliers = np.abs(residual) < tolerance
    beyond = side * residual > 3 * tolerance
    best = int(np.argmax(inliers.sum(axis=1) - RANSAC_VIOLATION_COST * beyond.sum(axis=1)))
    if inliers[best].sum() < 8:
        return None
    slope, offset = np.polyfit(forward[inliers[best]], left[inliers[best]], 1)
    return float(slope), float(offset)


RANSAC_TRIALS = 300
RANSAC_TOL_M = 0.04
RANSAC_VIOLATION_COST = 3
MAX_WALL_SLOPE = 0.6  # the car may be turned up to ~30 degrees from the hallway


def fit_walls_bev(forward: np.ndarray, left: np.ndarray) -> tuple[Wall, Wall] | None:
    rng = np.random.default_rng(0)  # deterministic: the same frame, the same answer
    left_wall = _ransac_wall(forward, left, rng, +1.0)
    right_wall = _ransac_wall(forward, left, rng, -1.0)
    if left_wall is None or right_wall is None:
        return None
    return left_wall, right_wall


def find_blobs_bev(
    forward: np.ndarray,
    left: np.ndarray,
    seen: np.ndarray,
    at_bottom: np.ndarray,
    walls: tuple[Wall, Wall],
    params: Params,
) -> list[Blob]:
    """Obstacles: runs of columns whose floor ends well inside the walls."""
    (ls, lo), (rs, ro) = walls
    wall_left = ls * forward + lo
    wall_right = rs * forward + ro
    margin = params.wall_margin_m
    inside = seen & (left < wall_left - margin) & (left > wall_right + margin)
    obstacle = inside | at_bottom
    blobs = []
    edges = np.flatnonzero(np.diff(np.r_[0, obstacle.astype(np.int8), 0]))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        if stop - start < params.min_blob_cols:
            continue
        run = slice(start, stop)
        near = float(np.min(np.where(seen[run], forward[run], 0.0)))
        z = max(near, 0.05)
        width_m = (ls * z + lo) - (rs * z + ro)
        if width_m <= 0.3:
            continue
        # Columns to lateral metres at the run's nearest depth (the rays of its edges).
        focal = (len(forward) / 2) / math.tan(math.radians(params.fov_deg) / 2)
        y_hi = -((start - len(forward) / 2) / focal) * z
        y_lo = -((stop - len(forward) / 2) / focal) * z
        u_lo = ((ls * z + lo) - y_hi) / width_m
        u_hi = ((ls * z + lo) - y_lo) / width_m
        blobs.append(Blob(float(u_lo), float(u_hi), z, int(start)))
    return blobs


def floor_mask(rgb: np.ndarray, params: Params) -> np.ndarray:
    """Boolean mask of floor pixels: the floor's colour, grout lines closed over, cut off at
    baseboards (much darker than grout), which keeps out a floor-coloured end wall."""
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    height, width = rgb.shape[:2]
    sample = lab[height - max(4, height // 20) :, width // 4 : 3 * width // 4].reshape(-1, 3)
    ref = np.median(sample, axis=0)
    chroma = np.hypot(lab[..., 1] - ref[1], lab[..., 2] - ref[2])
    ratio = lab[..., 0] / max(float(ref[0]), 1.0)
    tile = (chroma < params.floor_chroma_tol) & (np.abs(ratio - 1.0) < params.floor_light_tol)
    baseboard = (ratio < params.baseboard_ratio).astype(np.uint8)
    mask = cv2.morphologyEx(tile.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    clear = cv2.dilate(baseboard, np.ones((3, 3), np.uint8)) == 0
    mask = (mask.astype(bool) & clear).astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    return mask.astype(bool)


def free_space_boundary(floor: np.ndarray) -> np.ndarray:
    """Per column, the row where the floor seen from the bottom ends (float, (width,)).

    The floor at the bottom may be missing in a column (a close obstacle); then the boundary
    is the bottom row itself.
    """
    height, _ = floor.shape
    not_floor = ~floor[::-1]  # bottom row first
    first_gap = np.where(not_floor.any(axis=0), not_floor.argmax(axis=0), height)
    boundary: np.ndarray = (height - first_gap).astype(np.float64)
    return boundary  # the row just above the free floor


def decide(blobs: list[Blob], params: Params) -> Analysis:
    """Steps 4 and 5 on the blobs: the oracle's rule, in hallway-relative units."""
    near = sorted((b for b in blobs if b.depth_m < params.lookahead_m), key=lambda b: b.depth_m)
    lo_c, hi_c = 0.5 - params.corridor_half_u, 0.5 + params.corridor_half_u
    for index, blob in enumerate(near):
        if not (blob.u_hi > lo_c and blob.u_lo < hi_c):
            continue
        group = [b for b in near[index:] if b.depth_m - blob.depth_m < params.group_gap_m]
        group += [b for b in near[:index] if blob.depth_m - b.depth_m < params.group_gap_m]
        blockers = [b for b in group if b.u_hi > lo_c and b.u_lo < hi_c]
        block_lo = min(b.u_lo for b in blockers)
        block_hi = max(b.u_hi for b in blockers)
        gaps = _free_intervals([(b.u_lo, b.u_hi) for b in group])
        left = max((hi - lo for lo, hi in gaps if hi <= block_lo), default=0.0)
        right = max((hi - lo for lo, hi in gaps if lo >= block_hi), default=0.0)
        command = Command.LEFT if left > right + params.tie_margin_u else Command.RIGHT
        confidence = min(1.0, abs(left - right) / max(left + right, 1e-6))
        return Analysis(command, round(confidence, 3), None, tuple(blobs), left, right)
    return Analysis(Command.MIDDLE, 0.5, None, tuple(blobs))


def _free_intervals(occupied: list[tuple[float, float]]) -> list[tuple[float, float]]:
    gaps, u = [], 0.0
    for lo, hi in sorted(occupied):
        if lo > u:
            gaps.append((u, min(lo, 1.0)))
        u = max(u, hi)
    if u < 1.0:
        gaps.append((u, 1.0))
    return [(lo, hi) for lo, hi in gaps if hi > lo]
