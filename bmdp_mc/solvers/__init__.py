"""bmdp_mc.solvers: one way to solve a property of an interval MDP.

A :class:`Problem` (built by :meth:`Problem.reach`, :meth:`Problem.next`, :meth:`Problem.reward` or
:meth:`Problem.cumulative`) says what is solved, a frozen solver configuration how: :class:`IVI`
(interval value iteration, :mod:`.ivi` and :mod:`.rewards`) or :class:`Storm` (:mod:`.storm`).
:func:`solve` returns a :class:`Solution`; :func:`solve_natures` both resolutions of nature;
:func:`compare` the cross-check of the two solvers.
"""

from .compare import FALLBACK_STEPS, CrossCheck, compare
from .engines import IVI, Solver, Storm, selects_compiled, solve, solve_natures
from .ivi import DEFAULT_PRECISION
from .problem import Controller, Kind, Nature, Problem, Solution
from .storm import StormUnsupportedError

__all__ = ["Problem", "Kind", "Controller", "Nature", "Solution", "IVI", "Storm", "Solver", "solve",
           "solve_natures", "selects_compiled", "compare", "CrossCheck", "FALLBACK_STEPS", "DEFAULT_PRECISION", "StormUnsupportedError"]
