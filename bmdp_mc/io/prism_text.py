"""PRISM-language text that PRISM accepts but Storm's parser does not, rewritten for Storm.

Two differences between PRISM 4.8 and Storm 2.0's parser matter for real model files:

* PRISM accepts the model type (``mdp``, ``dtmc``, ...) anywhere at the top level, e.g. after the
  constants (PRISM's own ``zeroconf_dl_int.prism`` starts with ``const bool reset;``); Storm wants it
  first ("expecting <model type>").
* PRISM lets a constant's definition use a constant declared further down (``const int slot =
  2*sigma;`` before ``const int sigma = 1;`` in ``csma2_2_int.prism``); Storm refuses ("defining
  expression refers to unknown identifiers").

:func:`storm_compatible` moves the model type to the front of the first line and puts the constant
declarations in an order where each comes after the constants it uses, each declaration keeping to
the lines of one of the original ones, so Storm's error messages and state valuations still refer to
the lines of the user's file. The text is otherwise unchanged; the rewrite is only used when Storm
refuses the original.
"""

from __future__ import annotations

import re

__all__ = ["storm_compatible"]

_MODEL_TYPES = ("dtmc", "ctmc", "mdp", "pomdp", "ctmdp", "ma", "pta", "probabilistic", "stochastic",
                "nondeterministic")
_COMMENT = re.compile(r'//[^\n]*|"[^"\n]*"')
_CONST = re.compile(r"\bconst\s+(?:(?:int|double|bool)\s+)?([A-Za-z_]\w*)\s*(?:=[^;]*)?;")
_WORD = re.compile(r"[A-Za-z_]\w*")


def _blank_comments(text: str) -> str:
    """``text`` with every ``//`` comment and every quoted name replaced by spaces (offsets unchanged)."""
    return _COMMENT.sub(lambda m: " " * len(m.group(0)), text)


def storm_compatible(text: str) -> str:
    """The PRISM-language ``text`` rewritten as Storm's parser wants it (see the module docstring);
    ``text`` itself when it needs no change."""
    code = _blank_comments(text)
    text, code = _model_type_first(text, code)
    return _constants_in_order(text, code)


def _model_type_first(text: str, code: str) -> tuple[str, str]:
    words = list(_WORD.finditer(code))
    if not words or words[0].group(0) in _MODEL_TYPES:
        return text, code
    found = next((w for w in words if w.group(0) in _MODEL_TYPES and _top_level(code, w.start())), None)
    if found is None:
        return text, code
    start, end = found.span()
    keyword = found.group(0)
    blank = " " * (end - start)
    text = f"{keyword} {text[:start]}{blank}{text[end:]}"
    code = f"{keyword} {code[:start]}{blank}{code[end:]}"
    return text, code


def _top_level(code: str, pos: int) -> bool:
    """Whether ``pos`` lies outside every ``module ... endmodule``, ``rewards ... endrewards`` and
    declaration (``const``/``formula``/``label`` up to ``;``)."""
    before = code[:pos]
    for opening, closing in (("module", "endmodule"), ("rewards", "endrewards")):
        if len(re.findall(rf"\b{opening}\b", before)) > len(re.findall(rf"\b{closing}\b", before)):
            return False
    # an init ... endinit block (not the init of a variable declaration, which follows its range)
    if len(re.findall(r"(?:^|;|\bend\w+)\s*init\b", before)) > len(re.findall(r"\bendinit\b", before)):
        return False
    last = max(before.rfind(";"), -1)
    return not re.search(r"\b(const|formula|label|global)\b", before[last + 1:])


def _constants_in_order(text: str, code: str) -> str:
    decls = list(_CONST.finditer(code))
    names = [m.group(1) for m in decls]
    index = {name: i for i, name in enumerate(names)}
    uses = [
        {index[w] for w in _WORD.findall(m.group(0)[m.group(0).index(m.group(1)) + len(m.group(1)):]) if w in index}
        for m in decls
    ]
    order: list[int] = []
    state = [0] * len(decls)  # 0 new, 1 on the stack, 2 placed

    def place(i: int) -> None:
        if state[i] == 2:
            return
        if state[i] == 1:  # a cycle: leave it to Storm to report
            return
        state[i] = 1
        for j in sorted(uses[i]):
            if j != i:
                place(j)
        state[i] = 2
        order.append(i)

    for i in range(len(decls)):
        place(i)
    if order == list(range(len(decls))):
        return text
    pieces, last = [], 0
    for slot, i in zip(decls, order):
        pieces.append(text[last:slot.start()])
        pieces.append(text[decls[i].start():decls[i].end()].replace("\n", " ") + "\n" * text[slot.start():slot.end()].count("\n"))
        last = slot.end()
    pieces.append(text[last:])
    return "".join(pieces)
