"""Array namespaces: the law's maths on numpy arrays or on plain Python floats.

The law, the formation hops, prediction and the receive side are written
once against a small namespace ``xp`` (the Array API idea): numpy for the
engine's (trials, robots) batches, :data:`FLOAT` for an agent's one robot,
where a numpy call on a 0-d array costs ~1 µs and the same arithmetic on
floats ~20 ns. :func:`namespace` picks it from the operands.

Bit for bit: +, -, *, /, sqrt, abs, ceil, min and max are exact (IEEE) in
both. The transcendentals are not: numpy's float64 exp, arctan, arctan2 and
tanh use SIMD code (AVX-512 here) that differs from libm's by an ulp in a few
percent of inputs. So :data:`FLOAT` evaluates those with the numpy ufunc on
the one float (0.12-0.18 µs, arctan2 ~0.55 µs: numpy's binary ufuncs have no
scalar fast path; numpy's scalar path gives the bits of its array path,
tests/test_xp.py checks it) and returns a Python float: an agent's float path
and the engine's array path then agree exactly. numpy's float64 sin and cos
are libm's (no differing bit on 10^6 random inputs over the whole float64
range, tests/test_xp.py, which fails if a numpy build changes that), so
:data:`FLOAT` takes them from ``math`` (~40 ns instead of ~190 ns; a tick
computes about 15).

Only what the model needs is here; :data:`FLOAT` mirrors numpy's names.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np

_TINY = float(np.finfo(np.float64).tiny)


def _unary(ufunc: np.ufunc):
    def f(x: float) -> float:
        return float(ufunc(x))
    f.__name__ = ufunc.__name__
    return f


def _libm(fn):
    """``math``'s function, but NaN for ±inf as numpy gives (math raises)."""
    def f(x: float) -> float:
        try:
            return fn(x)
        except (ValueError, OverflowError):  # ±inf (a domain error in math, NaN in
            return math.nan  # numpy), or an int beyond float range
    f.__name__ = fn.__name__
    return f


def _arctan2(y: float, x: float) -> float:
    return float(np.arctan2(y, x))


def _ceil(x: float) -> float:
    try:
        return float(math.ceil(x))
    except (OverflowError, ValueError):  # inf, NaN: math raises, numpy passes them through
        return x


def _sqrt(x: float) -> float:
    # correctly rounded in both; math.sqrt raises where numpy gives NaN
    return math.sqrt(x) if x >= 0.0 else math.nan


def _where(cond: bool, a: Any, b: Any) -> Any:
    return a if cond else b


def _maximum(a: float, b: float) -> float:
    # numpy's: NaN if either is NaN (Python's max depends on the order)
    return a if (a >= b or a != a) else b


def _minimum(a: float, b: float) -> float:
    return a if (a <= b or a != a) else b


def _clip(x: float, low: float, high: float) -> float:
    return _minimum(_maximum(x, low), high)


def _not(x: bool) -> bool:
    return not x


#: numpy's names on one Python float each (bools for masks; ``any``/``all`` of
#: one value is the value). Never ``~`` on a Python bool: use logical_not.
FLOAT = SimpleNamespace(
    sin=_libm(math.sin), cos=_libm(math.cos), exp=_unary(np.exp), tanh=_unary(np.tanh),
    arctan=_unary(np.arctan), arctan2=_arctan2, sqrt=_sqrt, abs=abs, ceil=_ceil,
    where=_where, maximum=_maximum, minimum=_minimum, clip=_clip, any=bool, all=bool,
    logical_not=_not, tiny=_TINY, name="float",
)


def is_float(*values: object) -> bool:
    """Whether every value is a plain Python number (not a numpy scalar or array)."""
    for v in values:  # noqa: SIM110 (a loop: all(genexpr) costs 2x, ~15 calls per tick)
        if type(v) is not float and type(v) is not int:
            return False
    return True


def namespace(*values: object) -> Any:
    """:data:`FLOAT` if every value is a Python float or int, else numpy."""
    return FLOAT if is_float(*values) else np
