"""Figures of a plan on its map: the route the pessimistic policy takes, the pessimistic and
optimistic values, and simulated runs.

The figures read a :class:`PlanView`, which speaks of triangles only: per-triangle values and the
route as (triangle, next triangle, DFA state) steps. :func:`plan_view` is the one place that
computes a view from a :class:`~bmdp_mc.planning.Plan` and its abstraction, so that a change in how
abstract states are built changes that function only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from .plotting import add_legend, draw_triangulation, draw_workspace, map_legend_handles, save_figure, workspace_panels
from .triangulation import Triangulation
from .workspace import Workspace

if TYPE_CHECKING:
    from .planning import Plan

__all__ = ["RouteStep", "PlanView", "plan_view", "route_legs", "plot_route", "plot_values", "plot_trajectories",
           "STAGE_COLORS"]

#: Colours of the route's legs (one per DFA stage along the route), in order.
STAGE_COLORS: tuple[str, ...] = ("tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:cyan",
                                 "tab:olive", "navy", "darkgreen", "indigo")
#: A route stops after this many steps (a policy that never accepts may wander).
MAX_ROUTE_STEPS = 2000


@dataclass(frozen=True)
class RouteStep:
    """One step of the route: the policy in ``triangle`` at DFA state ``dfa_state`` aims at
    ``next_triangle``."""

    triangle: int
    next_triangle: int
    dfa_state: int


@dataclass(frozen=True, eq=False)
class PlanView:
    """What the plan figures show, per triangle of ``triangulation``.

    ``pessimistic`` / ``optimistic``: (n_triangles,) probability of the task from each triangle (the
    pessimistic policy's lower bound / the optimistic policy's upper bound; NaN where the plan has no
    value); ``route``: the steps the pessimistic policy aims at from the start; ``route_end``: why it
    stops (``accepted``, ``rejected``, ``loop``, ``no action``, ``not in the product``, ``too long``);
    ``segments``: optional (k, 2, 2) line segments drawn on the route figure (e.g. entry segments).
    """

    name: str
    formula: str
    triangulation: Triangulation
    pessimistic: np.ndarray
    optimistic: np.ndarray
    route: list[RouteStep]
    route_end: str
    segments: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def plan_view(plan: "Plan", name: str) -> PlanView:
    """The :class:`PlanView` of a plan: per triangle the values of being handed to it first (product
    states ``(s, delta(z0, L(q)))`` of its entry states ``s``: the smallest pessimistic lower bound and
    the largest optimistic upper bound over them; the start triangle shows the start state's values),
    and the route of the pessimistic policy from the
    plan's start, following the neighbour each chosen action aims at, into its most likely entry state
    (largest lower bound), and the DFA along the regions entered."""
    A, hybrid, product = plan.abstraction, plan.hybrid, plan.product
    tri = A.triangulation
    n = A.num_triangles
    letter = tri.region + 1
    owner = A.owners(plan.start_triangle)
    state_tri = owner[np.minimum(hybrid.model_state, len(owner) - 1)]
    first = hybrid.dfa_table[hybrid.dfa_initial, letter]  # (n,) DFA state after entering each triangle first
    values = {}
    for which, bound, pick, start in (("pessimistic", "lower", np.fmin, np.inf), ("optimistic", "upper", np.fmax, -np.inf)):
        v = np.full(n, start)
        keep = (state_tri >= 0) & (hybrid.dfa_state == first[np.maximum(state_tri, 0)])
        pick.at(v, state_tri[keep], getattr(hybrid.policy(which), bound)[keep])
        v[~np.isfinite(v)] = np.nan
        # a triangle whose entry alone decides the task: its value is known without the product
        v[hybrid.accepting[first]] = 1.0
        v[hybrid.rejecting[first]] = 0.0
        v[plan.start_triangle] = getattr(hybrid.policy(which), bound)[hybrid.initial]  # the start's own value
        values[which] = v
    choice = hybrid.policy("pessimistic").choice
    m = product.imdp
    route: list[RouteStep] = []
    seen = set()
    s, end = hybrid.initial, "too long"
    while len(route) < MAX_ROUTE_STEPS:
        q, z = int(state_tri[s]), int(hybrid.dfa_state[s])
        if hybrid.accepting[z] or hybrid.rejecting[z]:
            end = "accepted" if hybrid.accepting[z] else "rejected"
            break
        if (int(hybrid.model_state[s]), z) in seen:
            end = "loop"
            break
        seen.add((int(hybrid.model_state[s]), z))
        c = int(choice[s])
        edge = int(A.choice_edge[A.triangle_choice_offsets[q] + c]) if c >= 0 and q >= 0 else -1
        target = int(tri.neighbors[q, edge]) if edge >= 0 else -1
        if target < 0:
            end = "no action"
            break
        route.append(RouteStep(q, target, z))
        k = int(m.choice_offsets[s]) + c
        branches = np.arange(m.branch_offsets[k], m.branch_offsets[k + 1])
        into = branches[state_tri[m.successors[branches]] == target]
        if not len(into):
            end = "not in the product"
            break
        s = int(m.successors[into[np.argmax(m.lower[into])]])
    return PlanView(name, plan.spec, tri, values["pessimistic"], values["optimistic"], route, end)


def route_legs(view: PlanView) -> list[tuple[str, list[RouteStep]]]:
    """The route cut into legs, one per DFA stage along it, each labelled ``from -> to`` with the
    regions whose entry ends the previous leg and this one (``start`` for the first)."""
    names = view.triangulation.region_names
    region = view.triangulation.region

    def place(t: int) -> str:
        return names[region[t]] if region[t] >= 0 else f"triangle {t}"

    legs: list[tuple[str, list[RouteStep]]] = []
    steps: list[RouteStep] = []
    origin = "start"
    for i, step in enumerate(view.route):
        steps.append(step)
        following = view.route[i + 1].dfa_state if i + 1 < len(view.route) else None
        if following is None or following != step.dfa_state:
            reached = place(step.next_triangle)
            if following is None and view.route_end != "accepted":
                reached += f" ({view.route_end})"
            legs.append((f"{origin} \u2192 {reached}", steps))
            origin, steps = place(step.next_triangle), []
    return legs


def _title(target: Any, headline: str, formula: str) -> None:
    """Title ``headline`` over the formula, on an Axes or (for several panels) a Figure."""
    text = f"{headline}\n{formula}" if formula else headline
    if hasattr(target, "suptitle"):
        target.suptitle(text, fontsize=10)
    else:
        target.set_title(text, fontsize=10)


def plot_route(ws: Workspace, view: PlanView, path: str | Path) -> Path:
    """The route of the pessimistic policy from the start: one arrow per step from the centroid of a
    triangle to that of the triangle its action aims at, the triangles of each leg (DFA stage)
    shaded in the leg's colour; the legend names the legs."""
    from matplotlib.lines import Line2D

    tri = view.triangulation
    fig, (ax,) = workspace_panels(ws, 1, width=7.0)
    draw_triangulation(ax, tri, color="0.82", linewidth=0.3)
    draw_workspace(ax, ws)
    c = tri.centroids
    handles = []
    for k, (label, steps) in enumerate(route_legs(view)):
        color = STAGE_COLORS[k % len(STAGE_COLORS)]
        q = np.array([s.triangle for s in steps])
        nxt = np.array([s.next_triangle for s in steps])
        ax.tripcolor(tri.vertices[:, 0], tri.vertices[:, 1], tri.triangles[q], facecolors=np.zeros(len(q)),
                     cmap=_single(color), alpha=0.22, edgecolors="none", zorder=1.5)
        d = c[nxt] - c[q]
        ax.quiver(c[q, 0], c[q, 1], d[:, 0], d[:, 1], angles="xy", scale_units="xy", scale=1, color=color,
                  width=0.0035, headwidth=4, headlength=4.5, headaxislength=4, zorder=6)
        handles.append(Line2D([], [], color=color, linewidth=2,
                              label=f"leg {k + 1}: {label} ({len(steps)} steps, DFA state {steps[0].dfa_state})"))
    if view.segments is not None and len(view.segments):
        from matplotlib.collections import LineCollection

        ax.add_collection(LineCollection(view.segments, colors="black", linewidths=1.0, zorder=5))
        handles.append(Line2D([], [], color="black", linewidth=1.0, label="segment"))
    handles.append(Line2D([], [], color="0.82", linewidth=0.8, label="triangle edge"))
    add_legend(fig, handles + map_legend_handles(ws), columns=2, title_lines=2)
    steps = len(view.route)
    _title(ax, f"{view.name}: route of the pessimistic policy from the start ({steps} steps, {view.route_end})",
           view.formula)
    return save_figure(fig, path)


def _single(color: str) -> Any:
    from matplotlib.colors import ListedColormap

    return ListedColormap([color])


def plot_values(ws: Workspace, view: PlanView, path: str | Path) -> Path:
    """Two maps on one linear [0, 1] colour scale: per triangle the probability of the task when
    starting there, guaranteed by the pessimistic policy (its lower bound) and at best (the optimistic
    policy's upper bound); regions outlined; grey: no value (not in the product)."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.patches import Patch

    tri = view.triangulation
    fig, axes = workspace_panels(ws, 2, width=5.0, extra_height=0.6)
    norm = Normalize(0.0, 1.0)
    cmap = "viridis"
    missing = False
    panels = (("pessimistic", "guaranteed: pessimistic policy, lower bound"),
              ("optimistic", "at best: optimistic policy, upper bound"))
    for ax, (which, label) in zip(axes, panels):
        values = getattr(view, which)
        ok = np.isfinite(values)
        missing |= bool((~ok).any())
        ax.set_facecolor("0.88")
        ax.tripcolor(tri.vertices[:, 0], tri.vertices[:, 1], tri.triangles[ok], facecolors=values[ok],
                     cmap=cmap, norm=norm, edgecolors="none", zorder=1)
        draw_workspace(ax, ws, tint=False, background=False)
        if ok.any():
            lo, hi = float(np.nanmin(values)), float(np.nanmax(values))
            label += f"\nrange over triangles [{lo:.3g}, {hi:.3g}]"
        ax.set_title(label, fontsize=9)
    for ax in axes[1:]:
        ax.set_ylabel("")
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=axes, shrink=0.85, pad=0.02,
                 label=f"probability of satisfying {view.name}")
    handles = map_legend_handles(ws, tint=False)
    if missing:
        handles.append(Patch(facecolor="0.88", edgecolor="none", label="no value (not in the product)"))
    add_legend(fig, handles, title_lines=2)
    _title(fig, f"{view.name}: probability of satisfying the task when starting in each triangle", view.formula)
    return save_figure(fig, path)


def plot_trajectories(ws: Workspace, tri: Triangulation, paths: Sequence[np.ndarray], success: Sequence[bool],
                      path: str | Path, *, title: str = "", formula: str = "") -> Path:
    """Simulated paths over the map: successful runs in green, failed ones in red (end marked x)."""
    from matplotlib.lines import Line2D

    fig, (ax,) = workspace_panels(ws, 1, width=7.0)
    draw_triangulation(ax, tri, color="0.85", linewidth=0.3)
    draw_workspace(ax, ws)
    ok = np.asarray(success, dtype=bool)
    for p, good in zip(paths, ok):
        color = "tab:green" if good else "tab:red"
        ax.plot(p[:, 0], p[:, 1], color=color, linewidth=0.6, alpha=0.8, zorder=6)
        if not good:
            ax.plot(*p[-1], marker="x", color=color, markersize=6, zorder=7)
    handles = [Line2D([], [], color="tab:green", label=f"successful run ({int(ok.sum())})")]
    if (~ok).any():
        handles.append(Line2D([], [], color="tab:red", marker="x", label=f"failed run, x at its end ({int((~ok).sum())})"))
    add_legend(fig, handles + map_legend_handles(ws) + [Line2D([], [], color="0.85", label="triangle edge")],
               title_lines=2 if formula else 1)
    _title(ax, title, formula)
    return save_figure(fig, path)
