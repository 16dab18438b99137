"""The BMDP abstraction of a workspace: local controllers per triangle edge on a locally consistent
Markov chain, interval transition probabilities over entry states, and the abstraction file.

``build(workspace, **options) -> Abstraction``, ``refine(abstraction, spec, ...) -> Abstraction``,
``Abstraction.save(path)``, ``load(path)``.

Modules: :mod:`.chain` (the locally consistent chain on a triangle), :mod:`.controllers` (policy
iteration for the local controllers), :mod:`.entry` (entry states, the switching rule and the landing
intervals), :mod:`.sparse_lu` (the landing chains' block solves), :mod:`.intervals` (the interval MDP),
:mod:`.model` (the :class:`Abstraction`), :mod:`.store` (the file format), :mod:`.build` (parallel
construction), :mod:`.refinement` (splitting entry segments until a task's range closes),
:mod:`.start` (another start point), :mod:`.montecarlo` (Euler-Maruyama exit simulation),
:mod:`.validate` (Monte Carlo validation).
"""

from .build import AbstractionError, build
from .model import Abstraction, ActionError
from .refinement import refine
from .store import FORMAT, load

__all__ = ["build", "refine", "load", "Abstraction", "AbstractionError", "ActionError", "FORMAT"]
