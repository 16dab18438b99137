"""The interface of the main job's methods (:mod:`bmdp_mc.experiment`): what a method gets
(:class:`Context`) and what it returns (:class:`Row` per spec), and the stages it records."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

from .workspace import Workspace

__all__ = ["FIGURES", "Row", "Stage", "Context"]

#: The figures of each spec: key in a row's ``figures`` -> file name stem after ``<spec>_``.
FIGURES: dict[str, str] = {"route": "route", "values": "values", "trajectories": "trajectories"}


@dataclass
class Row:
    """One line of the table: a method on a spec. ``extra`` holds method-specific JSON fields."""

    method: str
    spec: str
    abstraction_seconds: float | None
    policy_seconds: float
    success_rate: float
    lower: float | None
    upper: float | None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The row as a flat JSON object."""
        d = asdict(self)
        return {**{k: v for k, v in d.items() if k != "extra"}, **d["extra"]}


@dataclass
class Stage:
    """One step of the job and its wall time: ``name`` (e.g. ``phiG simulate``), ``seconds``, ``detail``."""

    name: str
    seconds: float
    detail: str = ""

    def line(self) -> str:
        """The stage as one aligned line."""
        return f"{self.name:<22} {self.seconds:>9.3f} s  {self.detail}".rstrip()


@dataclass
class Context:
    """What every method gets: the workspace, the output directory and the run options."""

    workspace: Workspace
    out: Path
    runs: int
    seed: int
    density: float
    jobs: int | None
    log: Callable[[str], None]
    #: Method-specific options from the command line, e.g. ``imdp_seconds``.
    options: dict[str, Any] = field(default_factory=dict)
    #: Target triangle count of the abstraction (None: the map's).
    triangles: int | None = None
    #: Image format of the figures (``png`` or ``svg``).
    figure_format: str = "png"
    #: Memory budget of a plan in bytes (None: none; see :func:`bmdp_mc.planning.plan`).
    max_memory: int | None = None
    #: The stages done so far (:meth:`stage`).
    stages: list[Stage] = field(default_factory=list)

    def stage(self, name: str, seconds: float, detail: str = "") -> None:
        """Record a finished stage and log its line."""
        self.stages.append(Stage(name, seconds, detail))
        self.log(self.stages[-1].line())

    def figure(self, spec: str, kind: str) -> Path:
        """Path of figure ``kind`` (a key of :data:`FIGURES`) of ``spec`` in the output directory."""
        return self.out / f"{spec}_{FIGURES[kind]}.{self.figure_format}"
