"""`render_mode="rgb_array"`: a top view of the arena as an `[H, W, 3]` uint8 array, in the
CLI figure's colours (obstacles black, UAVs blue, active targets red, rounded-up targets as
red rings). Drawn with numpy, so rendering needs nothing beyond the package's dependencies."""

from __future__ import annotations

import numpy as np

SIZE = 400
UAV = (59, 102, 214)
TARGET = (214, 40, 40)
OBSTACLE = (20, 20, 20)


def _disc(img, xs, ys, centre, radius, colour, ring=False):
    d2 = (xs - centre[0]) ** 2 + (ys - centre[1]) ** 2
    mask = d2 <= radius * radius
    if ring:
        mask &= d2 >= (0.6 * radius) ** 2
    img[mask] = colour


def frame(env) -> np.ndarray:
    """The frame of the `_core.Env` `env` at its current step."""
    half = env.arena_half_width
    img = np.full((SIZE, SIZE, 3), 255, dtype=np.uint8)
    ticks = (np.arange(SIZE) + 0.5) / SIZE * 2 * half - half
    xs, ys = np.meshgrid(ticks, ticks[::-1])  # row 0 is the top (y = +half)
    uavs, targets, obstacles = env.positions()
    r_uav, r_target, r_obstacle = env.radii()
    captured = env.captured_at()
    for p in obstacles:
        _disc(img, xs, ys, p, r_obstacle, OBSTACLE)
    for j, p in enumerate(targets):
        _disc(img, xs, ys, p, r_target, TARGET, ring=captured[j] is not None)
    for p in uavs:
        _disc(img, xs, ys, p, r_uav, UAV)
    return img
