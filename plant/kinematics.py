"""Unicycle kinematics, equation (1) of Kwon & Chwa (2012).

    ẋ = v cos θ,   ẏ = v sin θ,   θ̇ = ω

The step is exact for (v, ω) held constant over the step (zero-order hold),
which is what a robot does between two commands. The world integrates the
robots with it, and the agents use it to predict an upstream robot forward
over the age of its last message: one model of motion for both.
"""

from __future__ import annotations

import numpy as np

from flexform.xp import FLOAT, is_float


def unicycle_step(
    x: np.ndarray, y: np.ndarray, theta: np.ndarray,
    v: np.ndarray, omega: np.ndarray, dt: float | np.ndarray, xp=None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Advance poses over ``dt`` seconds with constant (v, ω), exactly. Eq. (1).

    All arguments broadcast against each other (scalars or arrays of any
    shape, e.g. (trials, robots)). Returns (x, y, θ) with θ not wrapped, so
    that headings stay continuous in recorded data.

    Integrating (1) with constant v, ω from θ0:
        x = x0 + v/ω (sin(θ0 + ω dt) - sin θ0)
        y = y0 - v/ω (cos(θ0 + ω dt) - cos θ0)
    and, for |ω dt| -> 0, the straight-line limit written so that it is
    continuous:  Δx = v dt cos(θ0 + ω dt/2) · sinc(ω dt/2).

    The step computes in the floating dtype of its inputs (float64 unless
    they are all float32, say), like the law. ``xp``: flexform.xp.FLOAT if the
    caller knows every input is a Python float (skips the checks).
    """
    if xp is not FLOAT:
        if is_float(x, y, theta, v, omega, dt):  # one robot on Python floats (flexform/xp.py)
            xp = FLOAT
        else:
            xp, (x, y, theta, v, omega, dt) = np, _floats(x, y, theta, v, omega, dt)
    half = 0.5 * omega * dt
    chord = v * dt * sinc(half, xp)  # length of the chord of the arc
    mid = theta + half  # the chord points along the mid-step heading
    x_out, y_out = x + chord * xp.cos(mid), y + chord * xp.sin(mid)
    theta_out = theta + omega * dt
    if xp is np and theta_out.shape != x_out.shape:  # x, y, v did not take part: one shape for all
        theta_out = np.broadcast_to(theta_out, x_out.shape).copy()
    return x_out, y_out, theta_out


def _floats(*values):
    """The inputs as arrays of their common float dtype (a Python float does not
    widen float32); as they are when they are float arrays of one dtype already
    and the last (the step) is one too or a Python float."""
    first, last = values[0], values[-1]
    if type(first) is np.ndarray and first.dtype.kind == "f":
        dtype = first.dtype
        if (type(last) is float or (type(last) is np.ndarray and last.dtype == dtype)) and all(
                type(v) is np.ndarray and v.dtype == dtype for v in values[1:-1]):
            return values  # the hot case (engine and agents): nothing to convert
    dtype = np.result_type(*values)
    if dtype.kind != "f":
        dtype = np.dtype(np.float64)
    return tuple(np.asarray(v, dtype=dtype) for v in values)


#: the smallest normal number of each float dtype (sinc's stand-in for |h| = 0)
_TINY = {np.dtype(t): np.finfo(t).tiny for t in (np.float16, np.float32, np.float64)}


def sinc(h: np.ndarray, xp=None) -> np.ndarray:
    """sin(h)/h, = 1 at h = 0.

    Evaluated as sin(a)/a with a = max(|h|, tiny) (sin(h)/h is even), which
    needs no branch: for |h| below ~1e-8 (float64; ~1e-4 in float32) sin a
    rounds to a, so the quotient is exact without a series, and h = 0 gives
    sin(tiny)/tiny = 1. Cheaper than ``np.sinc`` (which scales by π and back
    and merges its zeros with a ``where``) and kept in the input dtype.
    ``xp``: flexform.xp.FLOAT if the caller knows ``h`` is a Python float.
    """
    if xp is FLOAT or is_float(h):
        a = FLOAT.maximum(abs(h), FLOAT.tiny)
        return FLOAT.sin(a) / a
    h = np.asarray(h)
    if h.dtype.kind != "f":
        h = h.astype(np.float64)
    a = np.maximum(np.abs(h), _TINY.get(h.dtype) or np.finfo(h.dtype).tiny)
    return np.sin(a) / a


def clip_command(
    v: np.ndarray, omega: np.ndarray, v_max: float | None, omega_max: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """Apply actuator limits |v| <= v_max, |ω| <= ω_max (None: no limit)."""
    if is_float(v, omega):
        return (v if v_max is None else FLOAT.clip(v, -v_max, v_max),
                omega if omega_max is None else FLOAT.clip(omega, -omega_max, omega_max))
    v, omega = np.asarray(v), np.asarray(omega)
    if v.dtype.kind != "f":
        v = v.astype(np.float64)
    if omega.dtype.kind != "f":
        omega = omega.astype(np.float64)
    if v_max is not None:
        v = np.clip(v, -v_max, v_max)
    if omega_max is not None:
        omega = np.clip(omega, -omega_max, omega_max)
    return v, omega
