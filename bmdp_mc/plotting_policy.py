"""Plots of a plan on its map: the policy's actions as arrows, a map of values, simulated trajectories.

All build on :mod:`bmdp_mc.plotting` (figure, map and triangulation layers) and show one DFA state of
the product: by default that of the initial product state.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from .plotting import draw_triangulation, draw_workspace, save_figure, workspace_figure

if TYPE_CHECKING:
    from .abstraction import Abstraction
    from .planning import HybridPolicy

__all__ = ["plot_policy_arrows", "plot_value_map", "plot_trajectories", "initial_dfa_state", "triangle_view"]


def initial_dfa_state(policy: "HybridPolicy") -> int:
    """The DFA state of the initial product state (the start's label already read)."""
    return int(policy.dfa_state[policy.initial])


def triangle_view(abstraction: "Abstraction", policy: "HybridPolicy", values: np.ndarray, z: int | None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per triangle, at DFA state ``z`` (default: the initial product state's): the smallest of
    ``values`` over its states in the product (NaN where none was built) and the local choice of the
    policy ``which`` at its state with the largest value (-1 where none)."""
    A = abstraction
    z = initial_dfa_state(policy) if z is None else z
    owner = A.state_triangle.copy()
    owner[A.start_state] = int(A.locate(np.asarray(policy.start, dtype=float)[None])[0])
    keep = (policy.dfa_state == z) & (owner[np.minimum(policy.model_state, len(owner) - 1)] >= 0)
    tri = owner[policy.model_state[keep]]
    vals = np.asarray(values, dtype=float)[keep]
    low = np.full(A.num_triangles, np.inf)
    np.minimum.at(low, tri, vals)
    order = np.lexsort((vals, tri))  # by triangle, then value: the last of each triangle is its best state
    last = np.flatnonzero(np.append(tri[order][1:] != tri[order][:-1], True))
    best = np.full(A.num_triangles, -1, dtype=np.int64)
    best[tri[order][last]] = np.flatnonzero(keep)[order][last]
    return np.where(np.isfinite(low), low, np.nan), best


def _slice(abstraction: "Abstraction", policy: "HybridPolicy", values: np.ndarray, z: int | None, fill) -> np.ndarray:
    """(n_triangles,) the smallest value over each triangle's product states at (., z); ``fill`` where none."""
    low, _ = triangle_view(abstraction, policy, values, z)
    return np.where(np.isnan(low), fill, low)


def plot_policy_arrows(abstraction: "Abstraction", policy: "HybridPolicy", path: str | Path, *,
                       which: str = "pessimistic", z: int | None = None) -> Path:
    """The triangulation with, per triangle, an arrow from its centroid to the midpoint of the edge its
    action aims at, in DFA state ``z`` (default: the initial product state's)."""
    A = abstraction
    r = policy.policy(which)
    _, best = triangle_view(A, policy, r.lower, z)
    choice = np.where(best >= 0, r.choice[np.maximum(best, 0)], -1)
    fig, ax = workspace_figure(A.workspace, width=7.0)
    draw_triangulation(ax, A.triangulation)
    draw_workspace(ax, A.workspace)
    q = np.flatnonzero(choice >= 0)
    edge = A.choice_edge[A.triangle_choice_offsets[q] + choice[q]]
    q, edge = q[edge >= 0], edge[edge >= 0]
    corners = A.triangles[q]
    mid = 0.5 * (corners[np.arange(len(q)), edge] + corners[np.arange(len(q)), (edge + 1) % 3])
    base = A.triangulation.centroids[q]
    d = 0.8 * (mid - base)
    ax.quiver(base[:, 0], base[:, 1], d[:, 0], d[:, 1], angles="xy", scale_units="xy", scale=1,
              color="tab:blue", width=0.003, zorder=5)
    ax.set_title(f"{which} policy, DFA state {initial_dfa_state(policy) if z is None else z}\n{policy.spec}",
                 fontsize=8)
    return save_figure(fig, path)


def plot_value_map(abstraction: "Abstraction", policy: "HybridPolicy", path: str | Path, *,
                   which: str = "pessimistic", bound: str = "lower", z: int | None = None) -> Path:
    """Per triangle, the ``bound`` (lower/upper) value of policy ``which`` in DFA state ``z``; on a
    log10 scale when the positive values span more than three orders of magnitude (blank: not in the
    product, or value 0 on the log scale)."""
    A = abstraction
    values = _slice(A, policy, getattr(policy.policy(which), bound), z, np.nan)
    positive = values[np.isfinite(values) & (values > 0)]
    log = positive.size > 0 and positive.min() < 1e-3
    if log:
        shown = np.where(values > 0, np.log10(np.where(values > 0, values, 1.0)), np.nan)
        vmin, label = float(np.floor(np.log10(positive.min()))), f"log10 {bound} value"
    else:
        shown, vmin, label = values, 0.0, f"{bound} value"
    fig, ax = workspace_figure(A.workspace, width=7.0)
    tri = A.triangulation
    art = ax.tripcolor(tri.vertices[:, 0], tri.vertices[:, 1], tri.triangles,
                       facecolors=np.ma.masked_invalid(shown), cmap="viridis", vmin=vmin,
                       vmax=0.0 if log else 1.0, zorder=1)
    draw_workspace(ax, A.workspace)
    fig.colorbar(art, ax=ax, shrink=0.8, label=label)
    ax.set_title(f"{bound} value of the {which} policy, DFA state {initial_dfa_state(policy) if z is None else z}\n"
                 f"{policy.spec}", fontsize=8)
    return save_figure(fig, path)


def plot_trajectories(abstraction: "Abstraction", paths: Sequence[np.ndarray], success: Sequence[bool],
                      path: str | Path, *, title: str = "") -> Path:
    """Simulated paths over the map: successful runs in green, failed ones in red (end marked x)."""
    A = abstraction
    fig, ax = workspace_figure(A.workspace, width=7.0)
    draw_triangulation(ax, A.triangulation, color="0.85", linewidth=0.3)
    draw_workspace(ax, A.workspace)
    for p, ok in zip(paths, success):
        color = "tab:green" if ok else "tab:red"
        ax.plot(p[:, 0], p[:, 1], color=color, linewidth=0.6, alpha=0.8, zorder=6)
        if not ok:
            ax.plot(*p[-1], marker="x", color=color, markersize=6, zorder=7)
    ax.set_title(title, fontsize=8)
    return save_figure(fig, path)

