"""The :class:`Abstraction`: the interval MDP over entry states of a workspace, the switching rule, and
the local controllers behind it (:mod:`.entry` describes the construction)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Callable

import numpy as np
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import cKDTree

from ..errors import BmdpError
from ..imdp import IMDP
from ..triangulation import Triangulation
from ..workspace import Workspace
from .chain import direction_vectors, nearest_in_table, node_table
from .entry import START_RADIUS, domain_corners, domain_planes, segment_of
from .montecarlo import edge_frames

__all__ = ["Abstraction", "ActionError", "EntryStates"]


class ActionError(BmdpError, ValueError):
    """A (triangle, action) pair that the abstraction does not have."""


@dataclass(frozen=True, eq=False)
class EntryStates:
    """The entry states ``(q, e, s)``, numbered from 0: ``triangle``, local ``edge`` and ``segment``
    (S,) of each, ``span`` (S, 2) its positions along the edge (distance from corner ``e``; the end
    segments reach to -inf / inf), and ``first[q, e]`` the number of segment 0 of edge ``e`` of ``q``
    (-1 for an edge without free neighbour)."""

    triangle: np.ndarray
    edge: np.ndarray
    segment: np.ndarray
    span: np.ndarray
    first: np.ndarray

    def __len__(self) -> int:
        return len(self.triangle)

    @cached_property
    def counts(self) -> np.ndarray:
        """(n, 3) number of segments of each edge (0 for an edge without free neighbour)."""
        out = np.zeros(self.first.shape, dtype=np.int64)
        np.add.at(out, (self.triangle, self.edge), 1)
        return out

    def breaks(self, q: int, e: int) -> np.ndarray:
        """The interior segment boundaries of edge ``e`` of ``q`` (distances from corner ``e``, increasing)."""
        first = int(self.first[q, e])
        return self.span[first + 1: first + int(self.counts[q, e]), 0].copy()


@dataclass(frozen=True, eq=False)
class Abstraction:
    """A BMDP abstraction over entry states.

    ``imdp`` states: the entry states ``0 .. S-1`` (``states``), the start state ``S`` (the
    workspace's start point, in triangle ``start_triangle``), ``failure`` = S + 1 and ``unresolved``
    = S + 2 (both absorbing). Every state of triangle ``q`` has ``q``'s actions in the order of
    :meth:`actions`. ``options`` holds the build options, ``seconds`` the build wall time. Controller
    data per triangle: the coarse nodes of its domain ``nodes[node_offsets[q]:node_offsets[q+1]]``;
    per triangle choice ``c`` (``choice_edge[c]`` its local target edge, -1 for ``idle``) the
    direction index of every node, rows ``choice_node_offsets[c]:choice_node_offsets[c+1]`` of ``policy``.
    """

    imdp: IMDP
    triangulation: Triangulation
    workspace: Workspace
    options: dict[str, Any]
    seconds: float
    states: EntryStates
    start_triangle: int
    node_offsets: np.ndarray
    nodes: np.ndarray
    choice_edge: np.ndarray
    choice_node_offsets: np.ndarray
    policy: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    # ------------------------------------------------------------------ structure
    @property
    def num_triangles(self) -> int:
        """Number of triangles."""
        return self.triangulation.num_triangles

    @property
    def start_state(self) -> int:
        """Index of the start state."""
        return len(self.states)

    @property
    def failure(self) -> int:
        """Index of the absorbing failure state."""
        return len(self.states) + 1

    @property
    def unresolved(self) -> int:
        """Index of the absorbing unresolved state (lower bounds: failure; upper bounds: acceptance)."""
        return len(self.states) + 2

    @cached_property
    def state_triangle(self) -> np.ndarray:
        """(num states,) triangle in charge of each IMDP state (-1 for failure and unresolved)."""
        return np.concatenate([self.states.triangle, [self.start_triangle, -1, -1]]).astype(np.int64)

    def owners(self, start_triangle: int | None = None) -> np.ndarray:
        """:attr:`state_triangle` with the start state in ``start_triangle`` (a plan's own start
        point, :func:`~.start.start_model`; default: the workspace's)."""
        out = self.state_triangle.copy()
        if start_triangle is not None:
            out[self.start_state] = start_triangle
        return out

    @property
    def delta(self) -> float:
        """The switching depth (world units): how far into a neighbour a robot goes before it takes over."""
        return float(self.options["delta"]) * float(self.options["h"])

    @property
    def start_radius(self) -> float:
        """Radius, in lattice spacings, around a start point of the chain's nodes behind its intervals."""
        return float(self.options.get("start_radius", START_RADIUS))

    @property
    def triangles(self) -> np.ndarray:
        """(n, 3, 2) corner coordinates of the triangles (counter-clockwise)."""
        return self.triangulation.points

    def locate(self, points: np.ndarray) -> np.ndarray:
        """Triangle index of each of the (m, 2) points, -1 outside the free space."""
        return self.triangulation.locate(points)

    def actions(self, q: int) -> list[int]:
        """The neighbour triangles ``q`` can aim for (action ``go<q'>``), in edge order; empty when
        ``q`` has no free neighbour (its only choice is ``idle``, failure with probability 1)."""
        self._check_triangle(q)
        nb = self.triangulation.neighbors[q]
        return [int(nb[e]) for e in range(3) if nb[e] >= 0]

    def triangle_choice(self, q: int, action: int) -> int:
        """Index into the controller arrays of ``q``'s controller aiming at neighbour ``action``."""
        targets = self.actions(q)
        if action not in targets:
            raise ActionError(f"triangle {q} has no action aiming at {action!r}; its actions aim at {targets}")
        return int(self.triangle_choice_offsets[q]) + targets.index(action)

    @cached_property
    def triangle_choice_offsets(self) -> np.ndarray:
        """(n + 1,) first controller index of each triangle."""
        counts = np.maximum((self.triangulation.neighbors >= 0).sum(axis=1), 1)
        return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    def states_of(self, q: int) -> np.ndarray:
        """The entry states of triangle ``q`` (state numbers)."""
        self._check_triangle(q)
        return np.flatnonzero(self.states.triangle == q)

    def state_intervals(self, state: int, action: int) -> dict[int, tuple[float, float]]:
        """``{successor state: (lo, hi)}`` of IMDP ``state`` under the action aiming at ``action``."""
        q = int(self.state_triangle[state])
        local = self.actions(q).index(action) if action in self.actions(q) else -1
        if local < 0:
            raise ActionError(f"triangle {q} has no action aiming at {action!r}; its actions aim at {self.actions(q)}")
        c = int(self.imdp.choice_offsets[state]) + local
        m = self.imdp
        b0, b1 = m.branch_offsets[c], m.branch_offsets[c + 1]
        return {int(s): (float(l), float(u)) for s, l, u in zip(m.successors[b0:b1], m.lower[b0:b1], m.upper[b0:b1])}

    def intervals(self, q: int, action: int, *, entry: np.ndarray | None = None) -> dict[int, tuple[float, float]]:
        """``{successor triangle or failure: (lo, hi)}`` for ``q``'s controller aiming at ``action``.

        With ``entry`` (a point where :meth:`switch` hands a robot to ``q``, :attr:`delta` inside one
        of its edges and more than :attr:`delta` inside the other sides of its domain, so that the
        abstraction resolves the hand-over; or the start point): the bounds over the entry state that
        point belongs to. Without: the hull over all entry states of ``q`` (and the start state, in the start
        triangle). Successor triangles are the triangles in charge next; ``failure`` and
        :attr:`unresolved` (a corner-zone hand-over) are themselves.
        """
        self.triangle_choice(q, action)
        if entry is not None:
            states = [self.entry_state(q, entry)]
        else:
            states = list(self.states_of(q)) + ([self.start_state] if q == self.start_triangle else [])
        out: dict[int, tuple[float, float]] = {}
        for s in states:
            per: dict[int, list[float]] = {}
            for succ, (lo, hi) in self.state_intervals(int(s), action).items():
                key = int(self.state_triangle[succ]) if succ < self.start_state else succ
                acc = per.setdefault(key, [0.0, 0.0])
                acc[0] += lo
                acc[1] += hi
            for key, (lo, hi) in per.items():
                old = out.get(key)
                hi = min(hi, 1.0)
                out[key] = (lo, hi) if old is None else (min(old[0], lo), max(old[1], hi))
            if entry is None and len(states) > 1:
                for key in out:
                    if key not in per:
                        out[key] = (0.0, out[key][1])
        return dict(sorted(out.items()))

    def entry_state(self, q: int, point: np.ndarray) -> int:
        """The IMDP state of a robot just handed to ``q`` at ``point``: the start state at the start
        point, else the entry state of the edge whose entry line is nearest, by position along it."""
        self._check_triangle(q)
        x = np.asarray(point, dtype=float).reshape(2)
        if q == self.start_triangle and np.allclose(x, self.workspace.start, rtol=0, atol=1e-12):
            return self.start_state
        normal, offset = edge_frames(self.triangles[q])
        d = x @ normal.T - offset
        interior = self.triangulation.neighbors[q] >= 0
        if not interior.any():
            raise ActionError(f"triangle {q} has no free neighbour, so no robot enters it")
        e = int(np.argmin(np.where(interior, np.abs(d - self.delta), np.inf)))
        return int(self.states_at(np.array([q]), np.array([e]), x[None])[0])

    def states_at(self, triangles: np.ndarray, edges: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(m,) entry state of robots handed to ``triangles`` across their local ``edges`` at ``points``."""
        out = np.empty(len(triangles), dtype=np.int64)
        for q, e in set(zip(triangles.tolist(), edges.tolist())):
            sel = (triangles == q) & (edges == e)
            a, b = self.triangles[q, e], self.triangles[q, (e + 1) % 3]
            length = float(np.hypot(*(b - a)))
            t = (points[sel] - a) @ (b - a) / length
            out[sel] = self.states.first[q, e] + segment_of(t, self.states.breaks(q, e))
        return out

    # ------------------------------------------------------------------ switching rule
    def domain(self, q: int) -> np.ndarray:
        """(3, 2) corners of the domain of ``q``: where ``q``'s controller stays in charge."""
        self._check_triangle(q)
        return domain_corners(self.triangles[q], self.triangulation.neighbors[q] >= 0, self.delta)

    @cached_property
    def domain_half_planes(self) -> tuple[np.ndarray, np.ndarray]:
        """The (num_triangles, 3, 2) normals and (num_triangles, 3) offsets of the sides of every triangle's
        domain (as :func:`~.entry.domain_planes` gives them for one triangle)."""
        n = self.num_triangles
        normal, offset = np.empty((n, 3, 2)), np.empty((n, 3))
        for q in range(n):
            normal[q], offset[q] = domain_planes(self.triangles[q], self.triangulation.neighbors[q] >= 0, self.delta)
        return normal, offset

    def switch(self, q: int | np.ndarray, points: np.ndarray) -> np.ndarray:
        """(m,) triangle in charge next of robots under the controller of ``q`` (one triangle, or one
        per point) at the (m, 2) ``points``: ``q`` inside its domain, the neighbour across the side
        left once the robot is in that neighbour's domain, the triangle holding the point otherwise
        (a corner zone), :attr:`failure` outside the free space."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        qs = np.broadcast_to(np.asarray(q, dtype=np.int64), (len(pts),))
        return self.handover(qs, pts)[0]

    def handover(self, triangles: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised switching rule: (next triangle or :attr:`failure`, local edge of the next triangle
        crossed (-1: no hand-over or a corner zone), whether the hand-over is resolved)."""
        normal, offset = self.domain_half_planes
        d = np.einsum("mkd,md->mk", normal[triangles], points) - offset[triangles]
        side = np.argmin(d, axis=1)
        stay = d[np.arange(len(points)), side] > 0.0
        out = triangles.copy()
        edge = np.full(len(points), -1, dtype=np.int64)
        resolved = np.ones(len(points), dtype=bool)
        free = self.workspace.in_free(points[~stay]) if (~stay).any() else np.zeros(0, dtype=bool)
        moving = np.flatnonzero(~stay)
        lost = moving[~free]
        out[lost] = self.failure
        moving = moving[free]
        nb = self.triangulation.neighbors[triangles[moving], side[moving]]
        ok = nb >= 0
        cand = np.maximum(nb, 0)
        dn = np.einsum("mkd,md->mk", normal[cand], points[moving]) - offset[cand]
        inside = ok & (dn.min(axis=1) > 0.0)
        took = moving[inside]
        out[took] = nb[inside]
        edge[took] = self.triangulation.back_edges[triangles[took], side[took]]
        corner = moving[~inside]
        if len(corner):
            located = self.locate(points[corner])
            out[corner] = np.where(located >= 0, located, self.failure)
            resolved[corner] = False
        return out, edge, resolved

    # ------------------------------------------------------------------ controllers
    def chain_nodes(self, q: int) -> np.ndarray:
        """(N, 2) coarse chain nodes of the domain of ``q`` (where its controllers are tabulated)."""
        self._check_triangle(q)
        return self.nodes[self.node_offsets[q]: self.node_offsets[q + 1]]

    def node_policy(self, q: int, action: int) -> np.ndarray:
        """(N,) control direction index at each coarse node of ``q`` for the action."""
        c = self.triangle_choice(q, action)
        return self.policy[self.choice_node_offsets[c]: self.choice_node_offsets[c + 1]]

    @cached_property
    def directions(self) -> np.ndarray:
        """(K, 2) control vectors (full speed) indexed by the policy's direction indices."""
        return float(self.workspace.robot.umax) * direction_vectors(int(self.options["directions"]))

    def control(self, q: int, action: int, points: np.ndarray) -> np.ndarray:
        """(m, 2) control of the local controller at the (m, 2) points: that of the node of ``q``
        nearest to the point's nearest lattice point (the nearest node itself inside the node set)."""
        return self.controller(q, action)(points)

    def controller(self, q: int, action: int) -> Callable[[np.ndarray], np.ndarray]:
        """The local controller of (``q``, ``action``) as a fast function ``points (m, 2) -> (m, 2)``."""
        key = ("controller", q, action)
        if key not in self._cache:
            directions = self.directions
            self._cache[key] = lambda points: directions[self.policy_at(q, action, points)]
        return self._cache[key]

    def policy_at(self, q: int, action: int, points: np.ndarray) -> np.ndarray:
        """(m,) direction index of the local controller at the (m, 2) points (nearest-lattice-point table)."""
        key = ("table", q, action)
        if key not in self._cache:
            lo, index = self.node_table(q)
            self._cache[key] = (lo, self.node_policy(q, action)[index])
        return nearest_in_table(self._cache[key], points, **self.frame)

    def nearest_node(self, q: int, points: np.ndarray) -> np.ndarray:
        """(m,) index (within ``q``) of the coarse node of ``q`` nearest to each of the (m, 2) points."""
        key = ("tree", q)
        if key not in self._cache:
            self._cache[key] = cKDTree(self.chain_nodes(q))
        return self._cache[key].query(np.asarray(points, dtype=float).reshape(-1, 2))[1]

    @cached_property
    def frame(self) -> dict[str, Any]:
        """The lattice: ``{"h", "origin"}`` (points ``origin + h (i, j)``)."""
        return {"h": float(self.options["h"]), "origin": np.asarray(self.options["origin"], dtype=float)}

    def node_table(self, q: int) -> tuple[np.ndarray, np.ndarray]:
        """Lowest lattice index of the bounding box of the domain of ``q`` (one lattice point of
        margin) and, per lattice point of the box, the index of the nearest node of ``q``."""
        key = ("lattice", q)
        if key not in self._cache:
            self._cache[key] = node_table(self.chain_nodes(q), self.domain(q), **self.frame)
        return self._cache[key]

    # ------------------------------------------------------------------ the chain's predictions
    def geometry(self, q: int):
        """The :class:`~.entry.TriangleGeometry` of ``q`` (what its landing chains know of it and its
        neighbours)."""
        from .build import triangle_geometry

        key = ("geometry", q)
        if key not in self._cache:
            self._check_triangle(q)
            self._cache[key] = triangle_geometry(self.triangulation, self.states, q, self.delta,
                                                 float(self.options["h"]), self.workspace.free)
        return self._cache[key]

    def landing(self, q: int, action: int):
        """The landing distribution of (``q``, ``action``) (:class:`~.entry.Landing`), recomputed
        bitwise as in the build."""
        from .build import landing_chain

        key = ("landing", q, action)
        if key not in self._cache:
            self._cache[key] = landing_chain(self, q, action)
        return self._cache[key]

    def exit_distribution(self, q: int, action: int, points: np.ndarray) -> dict[int, np.ndarray]:
        """The chain's probability of each successor state (entry states, failure, unresolved) for
        robots starting at the (m, 2) points under (``q``, ``action``): linear interpolation between
        the fine nodes (the nearest node's value outside their hull)."""
        key = ("interpolant", q, action)
        landing = self.landing(q, action)
        if key not in self._cache:
            self._cache[key] = (LinearNDInterpolator(landing.points, landing.probs), cKDTree(landing.points))
        linear, tree = self._cache[key]
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        values = linear(pts)
        outside = ~np.isfinite(values).all(axis=1)
        if outside.any():
            values[outside] = landing.probs[tree.query(pts[outside])[1]]
        return {int(c): values[:, i] for i, c in enumerate(landing.columns)}

    def _check_triangle(self, q: int) -> None:
        if not (isinstance(q, (int, np.integer)) and 0 <= q < self.num_triangles):
            raise ActionError(f"triangle index {q!r} outside 0..{self.num_triangles - 1}")

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> None:
        """Write the abstraction to one ``.npz`` file (see :mod:`bmdp_mc.abstraction.store`)."""
        from .store import save

        save(self, path)

    def summary(self) -> str:
        """One line: triangles, states, actions, transitions, build seconds."""
        m = self.imdp
        return (
            f"{self.num_triangles} triangles, {m.num_states} states, {m.num_choices} actions, "
            f"{m.num_transitions} transitions, {int(self.nodes.shape[0])} chain nodes, built in {self.seconds:.2f} s"
        )
