"""Numba model functions for the step-core tests (module level, so the compiled loop can cache them).

A pendulum-like oscillator with dry friction and a parameter vector
``p = (k, c, friction)``: ``x1' = x2``, ``x2' = −k sin x1 − c x2 − λ``,
``λ ∈ friction · Sign(x2)``.
"""

import numba
import numpy as np


@numba.njit(cache=True)
def f(t, x, p):
    out = np.empty(2)
    out[0] = x[1]
    out[1] = -p[0] * np.sin(x[0]) - p[1] * x[1]
    return out


@numba.njit(cache=True)
def g(t, x, p):
    out = np.empty(1)
    out[0] = x[1]
    return out


@numba.njit(cache=True)
def lb(t, p):
    return -p[2]


@numba.njit(cache=True)
def ub(t, p):
    return p[2]


@numba.njit(cache=True)
def f_no_args(t, x):
    out = np.empty(2)
    out[0] = x[1]
    out[1] = -np.sin(x[0])
    return out


@numba.njit(cache=True)
def g_no_args(t, x):
    out = np.empty(1)
    out[0] = x[1]
    return out


@numba.njit(cache=True)
def f_wrong_shape(t, x, p):
    return np.zeros(3)


@numba.njit(cache=True)
def f_nan_after_one(t, x, p):
    out = np.empty(2)
    out[0] = x[1]
    out[1] = np.nan if t > 1.0 else -x[0]
    return out


@numba.njit(cache=True)
def f_cubic(t, x, p):
    """``x' = p0 x³`` (blows up in finite time for p0 > 0), with a relay on x."""
    out = np.empty(1)
    out[0] = p[0] * x[0] ** 3
    return out


@numba.njit(cache=True)
def g_identity(t, x, p):
    out = np.empty(1)
    out[0] = x[0]
    return out


@numba.njit(cache=True)
def f_shrinks(t, x, p):
    """``f`` of the oscillator until ``t = p[3]``, then an array one entry short (a model bug)."""
    out = np.empty(2 if t <= p[3] else 1)
    out[0] = x[1]
    if t <= p[3]:
        out[1] = -p[0] * np.sin(x[0]) - p[1] * x[1]
    return out


@numba.njit(cache=True)
def f_cube(t, x):
    """``x' = x³``: blows up at ``t = 1/(2 x0²)``."""
    return x**3


@numba.njit(cache=True)
def g_first(t, x):
    return x[:1].copy()


@numba.njit(cache=True)
def lb_wavy(t, p):
    """A time-dependent friction bound ``−p[0] (1 + ½ sin t)``."""
    return -p[0] * (1.0 + 0.5 * np.sin(t))


@numba.njit(cache=True)
def ub_wavy(t, p):
    return p[0] * (1.0 + 0.5 * np.sin(t))


@numba.njit(cache=True)
def f_tuple(t, x, p):
    """:func:`f` returning a tuple (allocates nothing in the compiled loop)."""
    return (x[1], -p[0] * np.sin(x[0]) - p[1] * x[1])


@numba.njit(cache=True)
def jac_f_tuple(t, x, p):
    """``∂f/∂x`` of :func:`f_tuple`, a tuple of rows."""
    return ((0.0, 1.0), (-p[0] * np.cos(x[0]), -p[1]))


@numba.njit(cache=True)
def jac_f_array(t, x, p):
    """``∂f/∂x`` of :func:`f` as an array."""
    out = np.empty((2, 2))
    out[0, 0], out[0, 1] = 0.0, 1.0
    out[1, 0], out[1, 1] = -p[0] * np.cos(x[0]), -p[1]
    return out


@numba.njit(cache=True)
def g_tuple(t, x, p):
    """:func:`g` returning a one-tuple."""
    return (x[1],)


@numba.njit(cache=True)
def jac_g_flat(t, x, p):
    """``∂g/∂x`` as a flat tuple (one row: read as ``np.atleast_2d`` reads it)."""
    return (0.0, 1.0)


@numba.njit(cache=True)
def f_tuple_long(t, x, p):
    """A tuple one entry too long for the two states (a model bug)."""
    return (x[1], -p[0] * np.sin(x[0]), 0.0)


# -- a 3-state model whose Newton matrix has nearly dependent rows (the elimination route of the 3×3 solve) ---
# x0' = −K x1, x1' = −x1 + ½ sin x2 − λ, x2' = −x2, λ ∈ friction · Sign(x1) (g_tuple, the bounds lb and ub),
# p = (K, unused, friction). With h K = 10⁴ the Newton matrix J = I − h ∂f/∂x is
# [[1, hK, 0], [0, 1 + h, −½h cos x2], [0, 0, 1 + h]], whose |det J| / ∏ max_j |J_ij| ≈ 10⁻⁴ is below the
# cofactor route's guard.


@numba.njit(cache=True)
def f_skewed(t, x, p):
    return (-p[0] * x[1], -x[1] + 0.5 * np.sin(x[2]), -x[2])


@numba.njit(cache=True)
def jac_f_skewed(t, x, p):
    return ((0.0, -p[0], 0.0), (0.0, -1.0, 0.5 * np.cos(x[2])), (0.0, 0.0, -1.0))



# -- two pendulums coupled by a spring, each with dry friction of its own (n = 4, m = 2) ---------------------
# x = (q1, v1, q2, v2): q_i' = v_i, v_i' = −sin q_i − c v_i ± k (q2 − q1) − λ_i, λ_i ∈ μ Sign(v_i); p = (k, c).


@numba.njit(cache=True)
def f_coupled(t, x, p):
    spring = p[0] * (x[2] - x[0])
    return (x[1], -np.sin(x[0]) - p[1] * x[1] + spring, x[3], -np.sin(x[2]) - p[1] * x[3] - spring)


@numba.njit(cache=True)
def g_velocities(t, x, p):
    return (x[1], x[3])


@numba.njit(cache=True)
def e_offset(t, p):
    """An LTI input ``e(t) = p[1] sin t`` (reads ``p[1]``: with ``args`` of length 1 it reads past them)."""
    return p[1] * np.sin(t)


@numba.njit(cache=True)
def event_level(t, x, p):
    """An event ``x1 − p[3]`` (reads ``p[3]``: past the oscillator's three parameters)."""
    return x[0] - p[3]


@numba.njit(cache=True)
def f_faulty(t, x, p):
    """:func:`f` until ``t > 0.5``, then the fault ``p[3]`` selects: 0 raises, 1 divides by zero, 2 is NaN."""
    out = np.empty(2)
    out[0] = x[1]
    out[1] = -p[0] * np.sin(x[0]) - p[1] * x[1]
    if t > 0.5:
        if p[3] == 0.0:
            raise ValueError("a fault after t = 0.5")
        if p[3] == 1.0:
            out[1] = 1 // int(p[3] - 1.0)
        if p[3] == 2.0:
            out[1] = np.nan
    return out


@numba.njit(cache=True)
def jac_f_faulty(t, x, p):
    """``∂f/∂x`` of :func:`f_faulty`; NaN after ``t > 0.5`` when ``p[3] == 3``."""
    out = np.empty((2, 2))
    out[0, 0], out[0, 1] = 0.0, 1.0
    out[1, 0], out[1, 1] = -p[0] * np.cos(x[0]), -p[1]
    if t > 0.5 and p[3] == 3.0:
        out[1, 0] = np.nan
    return out


@numba.njit(cache=True)
def event_faulty(t, x, p):
    """An event ``x1 − 10`` that raises after ``t > p[3]``."""
    if t > p[3]:
        raise RuntimeError("an event fault")
    return x[0] - 10.0
