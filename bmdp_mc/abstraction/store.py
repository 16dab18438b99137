"""The abstraction file: one compressed ``.npz`` archive of plain arrays, read with ``allow_pickle=False``.

Members: ``format`` (the string :data:`FORMAT`), ``meta`` (UTF-8 JSON as uint8: the workspace in its
JSON form, build options and seconds, IMDP action names, label names and initial state), the IMDP
arrays (``imdp_*``), the triangulation (``tri_*``), the entry states (``state_*``) and the
controllers (``chain_*``): per controller the direction index (int8) of every coarse chain node, the
nodes themselves as integer lattice indices (``chain_lattice``: the first node's index and then each
node's step from the one before, which compresses to almost nothing; nodes are the lattice points
``origin + h (i, j)`` of the build options, recomputed bitwise on loading). Members that compress
are deflated, the others (the interval bounds: full-precision floats) stored
(:func:`~bmdp_mc.npzfile.write_archive`). Loading never executes code from the file; a file of
another format version, or missing or inconsistent members, raises
:class:`~bmdp_mc.errors.AbstractionFileError`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import AbstractionFileError, BmdpError
from ..imdp import IMDP
from ..npzfile import read_members, typed_meta, write_archive
from ..triangulation import Triangulation
from ..workspace import Workspace
from .build import CONSTRUCTION
from .chain import from_lattice, to_lattice
from .model import Abstraction, EntryStates

__all__ = ["FORMAT", "save", "load"]

#: Format identifier and version written into every file: 4 compressed, nodes as lattice indices,
#: construction 4 of the intervals.
FORMAT = "bmdp_mc-abstraction/4"
#: Older format versions, refused with what they are and the command that rebuilds them.
OLD_FORMATS = {
    "bmdp_mc-abstraction/1": "made by an older construction (intervals over triangles, not entry states)",
    "bmdp_mc-abstraction/2": "in the older uncompressed layout (chain nodes as coordinates)",
    "bmdp_mc-abstraction/3": "made by an older construction of the intervals",
}

_ARRAYS = {
    "imdp_choice_offsets": np.int64,
    "imdp_branch_offsets": np.int64,
    "imdp_successors": np.int64,
    "imdp_lower": np.float64,
    "imdp_upper": np.float64,
    "imdp_choice_actions": np.int64,
    "imdp_labels": np.bool_,
    "tri_vertices": np.float64,
    "tri_triangles": np.int64,
    "tri_neighbors": np.int64,
    "tri_region": np.int64,
    "chain_node_offsets": np.int64,
    "chain_lattice": np.int64,
    "chain_choice_edge": np.int64,
    "chain_choice_node_offsets": np.int64,
    "chain_policy": np.int8,
    "state_triangle": np.int64,
    "state_edge": np.int64,
    "state_segment": np.int64,
    "state_span": np.float64,
    "state_first": np.int64,
}


def save(abstraction: Abstraction, path: str | Path) -> None:
    """Write ``abstraction`` to ``path`` (one ``.npz`` file, compressed where that helps, atomically)."""
    a, m, t = abstraction, abstraction.imdp, abstraction.triangulation
    label_names = list(m.labels)
    meta = {
        "workspace": a.workspace.to_dict(),
        "options": a.options,
        "seconds": a.seconds,
        "action_names": list(m.action_names),
        "label_names": label_names,
        "initial": m.initial,
        "region_names": list(t.region_names),
        "start_triangle": a.start_triangle,
    }
    arrays = {
        "imdp_choice_offsets": m.choice_offsets,
        "imdp_branch_offsets": m.branch_offsets,
        "imdp_successors": m.successors,
        "imdp_lower": m.lower,
        "imdp_upper": m.upper,
        "imdp_choice_actions": m.choice_actions,
        "imdp_labels": np.array([m.labels[k] for k in label_names], dtype=bool).reshape(len(label_names), -1),
        "tri_vertices": t.vertices,
        "tri_triangles": t.triangles,
        "tri_neighbors": t.neighbors,
        "tri_region": t.region,
        "chain_node_offsets": a.node_offsets,
        "chain_lattice": _lattice_steps(a.nodes, a.frame),
        "chain_choice_edge": a.choice_edge,
        "chain_choice_node_offsets": a.choice_node_offsets,
        "chain_policy": a.policy,
        "state_triangle": a.states.triangle,
        "state_edge": a.states.edge,
        "state_segment": a.states.segment,
        "state_span": a.states.span,
        "state_first": a.states.first,
    }
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        write_archive(f, fmt=FORMAT, meta=meta, arrays=arrays)


def load(path: str | Path) -> Abstraction:
    """Read an abstraction written by :func:`save`, without recomputation."""
    try:
        members = read_members(path, fmt=FORMAT, kind="an abstraction file", error=AbstractionFileError)
    except AbstractionFileError as exc:
        for old, what in OLD_FORMATS.items():
            if repr(old) in str(exc):
                raise AbstractionFileError(f"{path}: {what}; rebuild it with: bmdp-mc abstract WORKSPACE -o FILE") from None
        raise
    try:
        abstraction = _decode(members)
    except (KeyError, ValueError, TypeError, IndexError, BmdpError) as exc:
        raise AbstractionFileError(f"{path}: corrupt abstraction file ({exc})") from None
    made = abstraction.options.get("construction")
    if made != CONSTRUCTION:
        raise AbstractionFileError(
            f"{path}: made by construction {made} of the intervals, this version uses {CONSTRUCTION}; "
            "rebuild it with: bmdp-mc abstract WORKSPACE -o FILE"
        )
    return abstraction


def _lattice_steps(nodes: np.ndarray, frame: dict) -> np.ndarray:
    """(N, 2) int64: the lattice index of the first node, then each node's index minus the previous one's."""
    ij = np.rint(to_lattice(nodes, **frame)).astype(np.int64)
    if not np.array_equal(from_lattice(ij, **frame), nodes):
        raise BmdpError("chain nodes off the lattice of the build options: the file would not give them back")
    return np.diff(ij, axis=0, prepend=np.zeros((1, 2), dtype=np.int64))


def _nodes(steps: np.ndarray, meta: dict) -> np.ndarray:
    """The (N, 2) world coordinates of the nodes stored by :func:`_lattice_steps`."""
    if steps.ndim != 2 or steps.shape[1] != 2:
        raise ValueError("inconsistent chain lattice")
    options = meta["options"]
    return from_lattice(np.cumsum(steps, axis=0), h=float(options["h"]),
                        origin=np.asarray(options["origin"], dtype=float))


def _decode(members: dict[str, np.ndarray]) -> Abstraction:
    meta = typed_meta(members, _ARRAYS)
    names = meta["label_names"]
    labels = members["imdp_labels"]
    if labels.shape[0] != len(names):
        raise ValueError("label table does not match the label names")
    imdp = IMDP(
        choice_offsets=members["imdp_choice_offsets"],
        branch_offsets=members["imdp_branch_offsets"],
        successors=members["imdp_successors"],
        lower=members["imdp_lower"],
        upper=members["imdp_upper"],
        action_names=tuple(meta["action_names"]),
        choice_actions=members["imdp_choice_actions"],
        labels={k: labels[i] for i, k in enumerate(names)},
        initial=int(meta["initial"]),
    )
    tri = Triangulation(
        members["tri_vertices"],
        members["tri_triangles"],
        members["tri_neighbors"],
        members["tri_region"],
        tuple(meta["region_names"]),
    )
    n = tri.num_triangles
    node_offsets = members["chain_node_offsets"]
    choice_node_offsets = members["chain_choice_node_offsets"]
    nodes, policy = _nodes(members["chain_lattice"], meta), members["chain_policy"]
    states = EntryStates(
        triangle=members["state_triangle"], edge=members["state_edge"], segment=members["state_segment"],
        span=members["state_span"], first=members["state_first"],
    )
    count = len(states.triangle)
    controllers = int(np.maximum((tri.neighbors >= 0).sum(axis=1), 1).sum())
    checks = [
        (imdp.num_states == count + 3, "IMDP states do not match the entry states"),
        (all(a.shape == (count,) for a in (states.edge, states.segment)) and states.span.shape == (count, 2),
         "entry states"),
        (states.first.shape == (n, 3) and (count == 0 or (states.triangle.min() >= 0 and states.triangle.max() < n)),
         "entry state triangles"),
        (0 <= int(meta["start_triangle"]) < n, "start triangle"),
        (node_offsets.shape == (n + 1,) and node_offsets[-1] == len(nodes), "chain node offsets"),
        (nodes.ndim == 2 and nodes.shape[1] == 2, "chain nodes"),
        (members["chain_choice_edge"].shape == (controllers,), "choice edges"),
        (choice_node_offsets.shape == (controllers + 1,), "choice node offsets"),
        (len(policy) == choice_node_offsets[-1], "chain policy"),
    ]
    for ok, what in checks:
        if not ok:
            raise ValueError(f"inconsistent {what}")
    workspace = Workspace.from_dict(meta["workspace"], source="embedded workspace")
    return Abstraction(
        imdp=imdp,
        triangulation=tri,
        workspace=workspace,
        options=meta["options"],
        seconds=float(meta["seconds"]),
        states=states,
        start_triangle=int(meta["start_triangle"]),
        node_offsets=node_offsets,
        nodes=nodes,
        choice_edge=members["chain_choice_edge"],
        choice_node_offsets=choice_node_offsets,
        policy=policy,
    )
