"""Size, memory and time of an abstraction build, estimated from the workspace and the density before
any work, and refused above a memory budget (``--max-memory``).

The chain has about ``free area x density`` nodes. Memory is a fixed cost per process, plus the
result's arrays (per node) in the main process, plus per worker the transient data of one batch of
triangles (per node of the batch). The constants were measured with ``/usr/bin/time -f %M`` on
``bmdp-mc abstract --jobs 1`` (models/warehouse.json at density 750: 255k nodes, 161 MiB peak;
a 60-triangle map at densities 3000 and 12000: 33k and 132k nodes, 155 and 355 MiB) and round the
per-node costs up (docs/errors.md has the table). The time estimate is rough (a factor of a few either way): it grows faster than
the node count when triangles hold many nodes each.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from ..abstraction.build import BATCH
from ..errors import ResourceError
from ..triangulation import DEFAULT_TRIANGLES
from ..workspace import Workspace
from .argtypes import format_bytes

__all__ = ["BuildEstimate", "estimate_build", "check_build", "check_plans", "default_max_memory", "MEMORY_SHARE",
           "TRANSITIONS_PER_TRIANGLE"]

#: Fixed memory of one process (interpreter, numpy, scipy, the triangulation).
PROCESS_BYTES = 100 * 2**20
#: Memory of the result per chain node (nodes, per-choice policies and exit distributions, and copies).
RESULT_BYTES_PER_NODE = 300
#: Transient memory of a worker per chain node of the batch it is solving.
BATCH_BYTES_PER_NODE = 5000
#: Build seconds per chain node on one process (measured: 255k nodes in 34 s) ...
SECONDS_PER_NODE = 1.3e-4
#: ... up to this many nodes per triangle; beyond, the time per node grows as (k / this) ** 1.6.
NODES_PER_TRIANGLE = 500
#: Transitions of the abstraction per triangle (measured 593 to 597 on the 20 and 50 m warehouses at the
#: default density; more at higher densities, whose edges have more segments).
TRANSITIONS_PER_TRIANGLE = 600
#: Default budget: this share of the machine's physical memory.
MEMORY_SHARE = 0.5


@dataclass(frozen=True)
class BuildEstimate:
    """Estimated chain nodes, triangles, worker processes, peak memory (bytes) and wall time (seconds)."""

    nodes: float
    triangles: int
    workers: int
    memory: float
    seconds: float

    def describe(self) -> str:
        """One phrase, e.g. ``about 255,000 chain nodes, 0.4 GiB of memory and 20 s``."""
        nodes = f"{self.nodes:,.0f}" if self.nodes < 1e12 else f"{self.nodes:.2g}"
        seconds = f"{self.seconds:.0f} s" if self.seconds < 1e7 else f"{self.seconds:.2g} s"
        return f"about {nodes} chain nodes, {format_bytes(self.memory)} of memory and {seconds}"


def default_max_memory() -> int:
    """:data:`MEMORY_SHARE` of this machine's physical memory, in bytes (4 GiB where it is unknown)."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 4 * 2**30
    return int(total * MEMORY_SHARE) if total > 0 else 4 * 2**30


def estimate_build(ws: Workspace, density: float, triangles: int | None = None, jobs: int | None = None) -> BuildEstimate:
    """The estimate for ``build(ws, density=density, triangles=triangles, jobs=jobs)``."""
    count = int(triangles or ws.triangles or DEFAULT_TRIANGLES)
    nodes = float(ws.free.area) * float(density)
    batches = max(1, math.ceil(count / BATCH))
    jobs = (os.cpu_count() or 1) if jobs is None else jobs
    workers = 0 if jobs <= 1 or batches == 1 else min(jobs, batches)
    batch_nodes = nodes * min(BATCH, count) / count
    memory = (PROCESS_BYTES * (1 + workers) + nodes * RESULT_BYTES_PER_NODE
              + max(workers, 1) * batch_nodes * BATCH_BYTES_PER_NODE)
    per_triangle = nodes / count
    seconds = nodes * SECONDS_PER_NODE * max(1.0, per_triangle / NODES_PER_TRIANGLE) ** 1.6 / max(workers, 1)
    return BuildEstimate(nodes, count, max(workers, 1), memory, seconds)


def check_build(estimate: BuildEstimate, max_memory: int, *, option: str = "--max-memory") -> None:
    """Raise :class:`ResourceError` when the estimated memory exceeds ``max_memory`` bytes; the message
    gives the estimate, the budget and the options that change them."""
    if estimate.memory > max_memory:
        raise ResourceError(
            f"refusing to build: the abstraction would need {estimate.describe()} "
            f"({estimate.triangles} triangles, {estimate.workers} process{'es' if estimate.workers > 1 else ''}), "
            f"more than the memory budget of {format_bytes(max_memory)}; lower --density or --jobs, "
            f"or raise the budget with {option}"
            + (f" (e.g. {option} {math.ceil(estimate.memory / 2**30)}G)" if estimate.memory < 2**50 else "")
        )


def check_plans(estimate: BuildEstimate, specs: dict[str, str], region_names: tuple[str, ...], max_memory: int) -> None:
    """Raise :class:`ResourceError` when planning one of ``specs`` (name: formula) on the abstraction of
    ``estimate`` would exceed ``max_memory`` bytes: the product has up to one copy of the abstraction's
    (estimated) transitions per DFA state that is neither accepting nor rejecting."""
    from ..experiment import PLAN_KERNELS
    from ..planning import plan_bytes
    from ..region_automaton import region_automaton

    transitions = estimate.triangles * TRANSITIONS_PER_TRIANGLE
    for name, spec in specs.items():
        live = region_automaton(spec, region_names)[1].live
        need = plan_bytes(PLAN_KERNELS, live * transitions)
        if need > max_memory:
            raise ResourceError(
                f"refusing to start: planning {name} on this map would need about {format_bytes(need)} of memory "
                f"(about {live * transitions:,} product transitions: {estimate.triangles} triangles, {live} DFA "
                f"states), more than the memory budget of {format_bytes(max_memory)}; use fewer triangles "
                f"(--triangles), or raise the budget with --max-memory (e.g. --max-memory {math.ceil(need / 2**30)}G)"
            )
