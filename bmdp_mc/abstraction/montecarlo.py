"""Vectorised Euler-Maruyama simulation of ``dx = u(x) dt + sigma dW`` until a path leaves a triangle.

Every path moves by ``u dt + sigma sqrt(dt) N(0, I)`` per step. A path has left the triangle when the
step's end point is outside (the edge is the first one the step's segment crosses), or, with the end
point still inside, when the Brownian bridge between the two points crosses an edge's line: for
distances ``d0, d1`` of the end points from the line that happens with probability
``exp(-2 d0 d1 / (sigma^2 dt))``, which removes the O(sqrt(dt)) bias of checking end points only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["LocalExits", "simulate_local_exits", "edge_frames"]


@dataclass(frozen=True)
class LocalExits:
    """Per path: the local ``edge`` it left through (-1: still inside after ``max_time``; 3: blocked), the exit
    ``time`` and the ``point`` (on the step's segment, or the step's end for a bridge crossing)."""

    edge: np.ndarray
    time: np.ndarray
    point: np.ndarray


def edge_frames(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inward unit normals (3, 2) and offsets (3,): signed distance to edge k is ``x @ n[k] - c[k]``."""
    a = corners
    b = np.roll(corners, -1, axis=0)
    d = b - a
    normal = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.hypot(d[:, 0], d[:, 1])[:, None]  # left of a->b: inside (CCW)
    return normal, np.einsum("kd,kd->k", normal, a)


def simulate_local_exits(
    corners: np.ndarray,
    control: Callable[[np.ndarray], np.ndarray],
    starts: np.ndarray,
    *,
    sigma: float,
    dt: float,
    rng: np.random.Generator,
    max_time: float = 100.0,
    blocked: Callable[[np.ndarray], np.ndarray] | None = None,
) -> LocalExits:
    """Simulate one path from each of the (m, 2) ``starts`` inside the counter-clockwise triangle
    ``corners`` under the feedback ``control(points) -> (k, 2)`` until it leaves the triangle; with
    ``blocked`` (points (k, 2) -> (k,) mask), a step ending at a blocked point (an obstacle) ends the
    path there with ``edge`` 3."""
    normal, offset = edge_frames(np.asarray(corners, dtype=float))
    x = np.array(starts, dtype=float).reshape(-1, 2)
    m = len(x)
    edge = np.full(m, -1, dtype=np.int64)
    when = np.full(m, np.nan)
    point = np.full((m, 2), np.nan)
    alive = np.arange(m)
    scale = sigma * np.sqrt(dt)
    bridge = -2.0 / (sigma * sigma * dt)
    steps = int(np.ceil(max_time / dt))
    for step in range(1, steps + 1):
        if not len(alive):
            break
        xa = x[alive]
        new = xa + control(xa) * dt + scale * rng.standard_normal(xa.shape)
        d0 = xa @ normal.T - offset  # (k, 3) distances before the step
        d1 = new @ normal.T - offset
        outside = d1 <= 0.0
        # first edge crossed along the segment: smallest crossing fraction
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(outside, d0 / (d0 - d1), np.inf)
        crossed = np.argmin(frac, axis=1)
        left = outside.any(axis=1)
        # Brownian-bridge crossing for the steps whose end point stayed inside
        p_cross = np.exp(bridge * np.maximum(d0, 0.0) * np.maximum(d1, 0.0))
        u = rng.random(d0.shape)
        hit = (u < p_cross) & ~left[:, None]
        bridged = hit.any(axis=1)
        bridge_edge = np.argmax(np.where(hit, p_cross, -1.0), axis=1)
        stop = blocked(new) if blocked is not None else np.zeros(len(new), dtype=bool)
        done = left | bridged | stop
        idx = alive[done]
        edge[idx] = np.where(stop[done], 3, np.where(left[done], crossed[done], bridge_edge[done]))
        when[idx] = step * dt
        f = np.where(left & ~stop, frac[np.arange(len(alive)), crossed], 1.0)[done]
        point[idx] = xa[done] + f[:, None] * (new[done] - xa[done])
        x[alive] = new
        alive = alive[~done]
    return LocalExits(edge=edge, time=when, point=point)
