"""The :class:`Abstraction`: the interval MDP of a workspace plus the local controllers behind it."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Callable

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from ..errors import BmdpError
from ..imdp import IMDP
from ..triangulation import Triangulation
from ..workspace import Workspace
from .chain import direction_vectors, nearest_in_table, node_table
from .intervals import merge_exits, successors_of
from .montecarlo import edge_frames

__all__ = ["Abstraction", "ActionError", "boundary_layer_shape"]


def boundary_layer_shape(wall: np.ndarray, one: np.ndarray, two: np.ndarray, d: np.ndarray, h: float) -> np.ndarray:
    """``phi(d)`` with ``phi(0) = 0``, ``phi(h) = 1`` for values ``wall, one, two`` at distances 0, h, 2h:
    the exponential ``(1 - r^(d/h)) / (1 - r)`` with the ratio ``r = (two - one) / (one - wall)`` of
    successive differences when ``0 < r < 1`` (a boundary layer decaying away from the wall; exact for
    ``exp(-p d)``), else linear ``d / h``."""
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (two - one) / (one - wall)
    ok = np.isfinite(r) & (r > 1e-12) & (r < 1 - 1e-9)
    rr = np.where(ok, r, 0.5)
    return np.where(ok, -np.expm1(d / h * np.log(rr)) / (1 - rr), d / h)


class ActionError(BmdpError, ValueError):
    """A (triangle, action) pair that the abstraction does not have."""


@dataclass(frozen=True, eq=False)
class Abstraction:
    """A BMDP abstraction: ``imdp`` (state i = triangle i, state ``failure`` = n absorbing) and the chain
    data of each choice (nodes of its triangle, control direction and exit distribution per node).

    ``options`` holds the build options (``density``, ``h``, ``directions``, ``triangles``, ...),
    ``seconds`` the build wall time. Chain arrays: the nodes of triangle q are
    ``nodes[node_offsets[q]:node_offsets[q+1]]``; the per-node ``policy`` (direction index) and
    ``exits`` (probability per local edge) of choice c are rows
    ``choice_node_offsets[c]:choice_node_offsets[c+1]``; ``choice_edge[c]`` is the local target edge
    (-1 for the ``idle`` and ``absorb`` choices).
    """

    imdp: IMDP
    triangulation: Triangulation
    workspace: Workspace
    options: dict[str, Any]
    seconds: float
    node_offsets: np.ndarray
    nodes: np.ndarray
    choice_edge: np.ndarray
    choice_node_offsets: np.ndarray
    policy: np.ndarray
    exits: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    # ------------------------------------------------------------------ structure
    @property
    def num_triangles(self) -> int:
        """Number of triangles (the failure state not counted)."""
        return self.triangulation.num_triangles

    @property
    def failure(self) -> int:
        """Index of the absorbing failure state."""
        return self.num_triangles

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
        self._check_state(q)
        c0, c1 = self.imdp.choice_offsets[q], self.imdp.choice_offsets[q + 1]
        nb = self.triangulation.neighbors[q]
        return [int(nb[e]) for e in self.choice_edge[c0:c1] if e >= 0]

    def choice(self, q: int, action: int) -> int:
        """Index of the IMDP choice of triangle ``q`` aiming at neighbour ``action``."""
        targets = self.actions(q)
        if action not in targets:
            raise ActionError(f"triangle {q} has no action aiming at {action!r}; its actions aim at {targets}")
        return int(self.imdp.choice_offsets[q]) + targets.index(action)

    def intervals(self, q: int, action: int) -> dict[int, tuple[float, float]]:
        """``{successor state: (lo, hi)}`` of the choice of ``q`` aiming at neighbour ``action``."""
        c = self.choice(q, action)
        b0, b1 = self.imdp.branch_offsets[c], self.imdp.branch_offsets[c + 1]
        m = self.imdp
        return {int(s): (float(l), float(u)) for s, l, u in zip(m.successors[b0:b1], m.lower[b0:b1], m.upper[b0:b1])}

    # ------------------------------------------------------------------ controllers
    def chain_nodes(self, q: int) -> np.ndarray:
        """(N, 2) chain nodes of triangle ``q``."""
        self._check_state(q)
        return self.nodes[self.node_offsets[q]: self.node_offsets[q + 1]]

    def node_policy(self, q: int, action: int) -> np.ndarray:
        """(N,) control direction index at each chain node of ``q`` for the action."""
        c = self.choice(q, action)
        return self.policy[self.choice_node_offsets[c]: self.choice_node_offsets[c + 1]]

    def node_exits(self, q: int, action: int) -> np.ndarray:
        """(N, 3) chain probability of leaving ``q`` through each local edge, per node."""
        c = self.choice(q, action)
        return self.exits[self.choice_node_offsets[c]: self.choice_node_offsets[c + 1]]

    @cached_property
    def directions(self) -> np.ndarray:
        """(K, 2) control vectors (full speed) indexed by the policy's direction indices."""
        return float(self.workspace.robot.umax) * direction_vectors(
            int(self.options["directions"]), float(self.options.get("angle", 0.0))
        )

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
        """(m,) direction index of the local controller at the (m, 2) points: a lookup of the nearest
        lattice point in a table holding, for each lattice point of the triangle's bounding box, the
        direction of the nearest node."""
        key = ("table", q, action)
        if key not in self._cache:
            lo, index = self.node_table(q)
            self._cache[key] = (lo, self.node_policy(q, action)[index])
        return nearest_in_table(self._cache[key], points, **self._frame)

    def nearest_node(self, q: int, points: np.ndarray) -> np.ndarray:
        """(m,) index (within ``q``) of the chain node of ``q`` nearest to each of the (m, 2) points."""
        return self._tree(q).query(np.asarray(points, dtype=float).reshape(-1, 2))[1]

    @cached_property
    def _frame(self) -> dict[str, Any]:
        return {
            "h": float(self.options["h"]),
            "origin": np.asarray(self.options.get("origin", (0.0, 0.0)), dtype=float),
            "angle": float(self.options.get("angle", 0.0)),
        }

    def node_table(self, q: int) -> tuple[np.ndarray, np.ndarray]:
        """Lowest lattice index of the bounding box of ``q`` (one lattice point of margin) and, per
        lattice point of the box, the index of the nearest node of ``q`` (:func:`~.chain.node_table`)."""
        key = ("lattice", q)
        if key not in self._cache:
            self._cache[key] = node_table(self.chain_nodes(q), self.triangles[q], **self._frame)
        return self._cache[key]

    def exit_distribution(
        self, q: int, action: int, points: np.ndarray, *, refine: bool = True
    ) -> dict[int, np.ndarray]:
        """The chain's probability of leaving ``q`` into each successor, at the (m, 2) points.

        Interpolated from the nodes (:meth:`exit_distribution_coarse`; at a node its own value);
        with ``refine``, points near the edges (within ``BAND = 2`` lattice spacings, or in a mesh
        triangle with a corner on an edge, nodes included), where the exit probability has a
        boundary layer thinner than the lattice and the nodes' own values are least accurate, use
        a locally refined chain instead (:func:`~bmdp_mc.abstraction.refine.refined_exits`,
        about 10 ms per point).
        """
        from .refine import BAND, refined_exits

        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        h = float(self.options["h"])
        exits = self.exit_distribution_coarse(q, action, pts)
        gap, nearest = self._tree(q).query(pts)
        at_node = gap <= 1e-9 * h  # a chain state: its own value
        exits[at_node] = self.node_exits(q, action)[nearest[at_node]]
        if refine:
            normal, offset = edge_frames(self.triangles[q])
            d = (pts @ normal.T - offset).min(axis=1)
            layer = (d < BAND * h) | self._interpolate(q, action, pts, boundary=True)[1]
            for i in np.flatnonzero((d > 0) & layer):
                exits[i] = refined_exits(self, q, action, pts[i])
        succ, probs = merge_exits(exits, successors_of(self.triangulation.neighbors[q], self.failure))
        return {int(t): probs[:, i] for i, t in enumerate(succ)}

    def exit_distribution_coarse(self, q: int, action: int, points: np.ndarray) -> np.ndarray:
        """(m, 3) the chain's probability of leaving ``q`` through each local edge, interpolated.

        At least ``h`` from every edge: piecewise-linear interpolation on a Delaunay mesh of the nodes
        of ``q`` and points on its edges (exit certain there; corners shared half and half). Within
        ``h`` of the nearest edge: ``v(0) + (v(h) - v(0)) phi(d)`` along the edge normal, ``v(0)``
        certain exit through the edge, ``v(h)`` and ``v(2h)`` interpolated and ``phi`` the
        exponential through the three values (:func:`boundary_layer_shape`). Points outside ``q``
        count as on its nearest edge.
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        h = float(self.options["h"])
        normal, offset = edge_frames(self.triangles[q])
        dist = pts @ normal.T - offset
        edge = np.argmin(dist, axis=1)
        d = np.maximum(dist[np.arange(len(pts)), edge], 0.0)
        near = d < h
        exits = self._interpolate(q, action, pts)
        if near.any():
            n_k = normal[edge[near]]
            base = pts[near] - d[near][:, None] * n_k  # foot on the edge
            one = self._interpolate(q, action, base + h * n_k)
            two = self._interpolate(q, action, base + 2 * h * n_k)
            wall = np.eye(3)[edge[near]]
            k = np.arange(len(base))
            phi = boundary_layer_shape(wall[k, edge[near]], one[k, edge[near]], two[k, edge[near]], d[near], h)
            exits[near] = wall + (one - wall) * phi[:, None]
        return exits

    def _interpolate(self, q: int, action: int, pts: np.ndarray, *, boundary: bool = False):
        """(m, 3) piecewise-linear interpolation of the per-edge exit probabilities on the mesh of
        :meth:`_mesh`; points in no mesh triangle take the nearest node's values. With ``boundary``
        also (m,) whether the point's mesh triangle has a corner on an edge of ``q``."""
        simplices, inverse, origin, boundary_values = self._mesh(q)
        nodes = int(self.node_offsets[q + 1] - self.node_offsets[q])
        values = np.concatenate([self.node_exits(q, action), boundary_values])
        out = np.empty((len(pts), 3))
        touches = np.ones(len(pts), dtype=bool)
        for lo in range(0, len(pts), 256):
            chunk = pts[lo: lo + 256]
            b = np.einsum("sij,msj->msi", inverse, chunk[:, None, :] - origin[None])  # (m, M, 2)
            bary = np.concatenate([b, 1.0 - b.sum(axis=2, keepdims=True)], axis=2)
            worst = bary.min(axis=2)
            best = np.argmax(worst, axis=1)
            w = bary[np.arange(len(chunk)), best]
            interp = np.einsum("mk,mke->me", w, values[simplices[best]])
            inside = worst[np.arange(len(chunk)), best] >= -1e-12
            if not inside.all():
                interp[~inside] = values[self.nearest_node(q, chunk[~inside])]
            out[lo: lo + 256] = interp
            touches[lo: lo + 256] = ~inside | (simplices[best] >= nodes).any(axis=1)
        return (out, touches) if boundary else out

    def _tree(self, q: int) -> cKDTree:
        key = ("tree", q)
        if key not in self._cache:
            self._cache[key] = cKDTree(self.chain_nodes(q))
        return self._cache[key]

    def _mesh(self, q: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Delaunay mesh of the nodes of ``q`` and points on its edges (spacing ``h/2``) and corners:
        (simplices (M, 3) into nodes-then-boundary points, inverse barycentric transforms (M, 2, 2),
        first corners (M, 2), exit probabilities (B, 3) of the boundary points)."""
        key = ("mesh", q)
        if key not in self._cache:
            corners = self.triangles[q]
            h = float(self.options["h"])
            points, values = [], []
            for e in range(3):
                a, b = corners[e], corners[(e + 1) % 3]
                count = max(2, int(np.ceil(np.hypot(*(b - a)) / (0.5 * h))))
                t = np.arange(1, count)[:, None] / count
                points.append(a + t * (b - a))
                values.append(np.tile(np.eye(3)[e], (count - 1, 1)))
            points.append(corners)
            values.append(0.5 * (np.eye(3) + np.roll(np.eye(3), 1, axis=0)))  # corner k: edges k and k-1
            allpoints = np.concatenate([self.chain_nodes(q), *points])
            simplices = Delaunay(allpoints).simplices
            p = allpoints[simplices]
            frame = np.stack([p[:, 0] - p[:, 2], p[:, 1] - p[:, 2]], axis=2)  # columns: edges from corner 2
            keep = np.abs(np.linalg.det(frame)) > 1e-14 * h * h
            inverse = np.linalg.inv(frame[keep])
            self._cache[key] = (simplices[keep], inverse, p[keep, 2], np.concatenate(values))
        return self._cache[key]

    def _check_state(self, q: int) -> None:
        if not (isinstance(q, (int, np.integer)) and 0 <= q < self.num_triangles):
            raise ActionError(f"triangle index {q!r} outside 0..{self.num_triangles - 1}")

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> None:
        """Write the abstraction to one ``.npz`` file (see :mod:`bmdp_mc.abstraction.store`)."""
        from .store import save

        save(self, path)

    def summary(self) -> str:
        """One line: triangles, actions, transitions, build seconds."""
        m = self.imdp
        return (
            f"{self.num_triangles} triangles, {m.num_choices - 1} actions, {m.num_transitions - 1} transitions, "
            f"{int(self.nodes.shape[0])} chain nodes, built in {self.seconds:.2f} s"
        )
