"""Checks of controller parameters (the scenario's ``controller.params``), shared by every law."""
from __future__ import annotations

import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np


def gain_scalar(key: str, value: Any, bound: str = "positive") -> float:
    """``value`` as a float > 0 (or >= 0); ValueError naming ``key`` otherwise."""
    expected = f"one {_BOUND_WORDS[bound]} number"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{key!r}: expected {expected}, found {value!r}")
    x = float(value)
    if not _BOUND_TESTS[bound](np.array(x)):
        raise ValueError(f"{key!r}: expected {expected}, found {x!r}")
    return x


_BOUND_WORDS = {"positive": "finite, > 0", "nonnegative": "finite, >= 0"}
_BOUND_TESTS = {
    "positive": lambda a: np.isfinite(a) & (a > 0.0),
    "nonnegative": lambda a: np.isfinite(a) & (a >= 0.0),
}


def reject_unknown_keys(params: Mapping[str, Any], known: tuple[str, ...]) -> None:
    """ValueError naming the first key of ``params`` not in ``known``."""
    for key in params:
        if key not in known:
            raise ValueError(f"{key!r}: unknown parameter; expected some of {', '.join(known)}")
