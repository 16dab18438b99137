"""The BMDP abstraction of a workspace: local controllers per triangle edge on a locally consistent
Markov chain, interval transition probabilities, and the abstraction file.

``build(workspace, **options) -> Abstraction``, ``Abstraction.save(path)``, ``load(path)``.

Modules: :mod:`.chain` (the locally consistent chain on a triangle), :mod:`.controllers` (policy
iteration for the local controllers), :mod:`.boundary` (the chain's finer states near the edges, and
which states the intervals range over), :mod:`.intervals` (intervals and the interval MDP),
:mod:`.model` (the :class:`Abstraction`), :mod:`.store` (the file format), :mod:`.build`
(parallel construction), :mod:`.refine` (locally refined predictions near edges),
:mod:`.montecarlo` (Euler-Maruyama exit simulation), :mod:`.validate` (Monte Carlo validation).
"""

from .build import AbstractionError, build
from .model import Abstraction, ActionError
from .store import FORMAT, load

__all__ = ["build", "load", "Abstraction", "AbstractionError", "ActionError", "FORMAT"]
