"""bmdp_mc: probabilistic model checking of stochastic robots against co-safe LTL tasks.

Table of contents (data flows one way):

* :mod:`bmdp_mc.ltl` -- co-safe LTL parsing and the minimal DFA of good prefixes;
* :mod:`bmdp_mc.workspace`, :mod:`bmdp_mc.triangulation` -- maps and their labelled discretisation;
* :mod:`bmdp_mc.abstraction` -- the bounded-parameter MDP of a robot on a triangulation;
* :mod:`bmdp_mc.imdp` -- the interval-MDP model class;
* :mod:`bmdp_mc.product` -- interval MDP x DFA;
* :mod:`bmdp_mc.solvers` -- ``solve(Problem, IVI() | Storm())``: interval value iteration and the Storm adapter;
* :mod:`bmdp_mc.checking` -- ``check(path, prop)`` on model files;
* :mod:`bmdp_mc.planning`, :mod:`bmdp_mc.simulation` -- policies for robots and their closed-loop runs;
* :mod:`bmdp_mc.io` -- exports and readers of PRISM, DRN, UMB and bmdp-tool formats.

Heavy dependencies (numpy, stormpy, matplotlib) are imported lazily, so that ``bmdp-mc`` handles a
Ctrl-C from its first moment (see docs/errors.md).
"""

from __future__ import annotations

import importlib

from .errors import BmdpError

__version__ = "0.1.0"

#: Public names resolved on first use: name -> module that defines it.
_LAZY = {
    "IMDP": "bmdp_mc.imdp",
    "check": "bmdp_mc.checking",
    "check_file": "bmdp_mc.checking",
    "Result": "bmdp_mc.checking",
    "Failure": "bmdp_mc.checking",
    "plan": "bmdp_mc.planning",
    "Plan": "bmdp_mc.planning",
    "export": "bmdp_mc.io",
}
_SUBMODULES = {
    "ltl", "workspace", "triangulation", "abstraction", "imdp", "product", "solvers", "checking",
    "planning", "simulation", "io", "baselines", "errors",
}

__all__ = ["BmdpError", "IMDP", "__version__", *_LAZY, *sorted(_SUBMODULES)]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    if name in _SUBMODULES:
        return importlib.import_module(f"bmdp_mc.{name}")
    raise AttributeError(f"module 'bmdp_mc' has no attribute {name!r}")
