"""Hints for a mistyped name: the nearest valid ones, in the words of an error message."""

from __future__ import annotations

import difflib
from typing import Iterable

__all__ = ["suggest"]


def suggest(word: str, choices: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` (up to three names, nearest first) for the valid
    ``choices`` closest to ``word``, or ``""`` when none is close."""
    near = difflib.get_close_matches(str(word), [str(c) for c in choices], n=3, cutoff=0.6)
    if not near:
        return ""
    return "; did you mean " + " or ".join(repr(n) for n in near) + "?"
