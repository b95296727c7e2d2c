"""Input checks shared by every public entry point.

Each helper names the offending parameter and says what was expected, so a user
never sees a traceback from deep inside numpy.
"""

from __future__ import annotations

import numpy as np

from .errors import ProblemError


def as_matrix(value, name: str, *, shape: tuple[int | None, int | None] | None = None) -> np.ndarray:
    """Return ``value`` as a finite 2-D float array, or raise ProblemError naming ``name``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ProblemError(f"{name} must be a real matrix, got {type(value).__name__}: {exc}") from None
    if arr.ndim == 0 and shape == (1, 1):
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise ProblemError(f"{name} must be a 2-D matrix, got an array with shape {arr.shape}")
    if shape is not None:
        for axis, want in enumerate(shape):
            if want is not None and arr.shape[axis] != want:
                raise ProblemError(f"{name} must have shape {_shape_text(shape)}, got {arr.shape}")
    if not np.isfinite(arr).all():  # the method: a call's µs, not np.all's
        raise ProblemError(f"{name} must be finite, it contains NaN or inf")
    return arr


def as_vector(value, name: str, *, size: int | None = None, allow_inf: bool = False) -> np.ndarray:
    """Return ``value`` as a 1-D float array (scalars broadcast to ``size``)."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ProblemError(f"{name} must be a real vector, got {type(value).__name__}: {exc}") from None
    if arr.ndim == 0 and size is not None:
        arr = np.full(size, float(arr))
    if arr.ndim != 1:
        raise ProblemError(f"{name} must be a 1-D vector, got an array with shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise ProblemError(f"{name} must have length {size}, got {arr.shape[0]}")
    if not np.isfinite(arr).all() and (not allow_inf or np.isnan(arr).any()):  # methods: a call's µs, not np.all's
        what = "NaN" if allow_inf else "NaN or inf"
        raise ProblemError(f"{name} must not contain {what}")
    return arr


def positive(value, name: str) -> float:
    """Return ``value`` as a float > 0 (a number, not a string or a bool), or raise ProblemError naming ``name``."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise ProblemError(f"{name} must be a positive number, got {value!r}")
    try:
        val = float(value)
    except (TypeError, ValueError):
        raise ProblemError(f"{name} must be a positive number, got {value!r}") from None
    if not np.isfinite(val) or val <= 0:
        raise ProblemError(f"{name} must be a positive finite number, got {value!r}")
    return val


def check_t_span(t_span) -> tuple[float, float]:
    try:
        t0, t1 = (float(v) for v in t_span)
    except (TypeError, ValueError):
        raise ProblemError(f"t_span must be a pair (t0, t1) of numbers, got {t_span!r}") from None
    if not (np.isfinite(t0) and np.isfinite(t1)) or t1 <= t0:
        raise ProblemError(f"t_span must satisfy t0 < t1 (finite), got {t_span!r}")
    return t0, t1


def positive_int(value, name: str) -> int:
    """Return ``value`` as an int ``>= 1`` (not a bool, not a float), or raise ProblemError naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ProblemError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def unit_interval(value, name: str) -> float:
    """Return ``value`` as a float in the closed interval ``[0, 1]`` (e.g. the θ of the θ-method)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)) or not (
            0.0 <= value <= 1.0):
        raise ProblemError(f"{name} must be a number in [0, 1], got {value!r}")
    return float(value)


def number_in(value, name: str, low: float, high: float) -> float:
    """Return ``value`` as a float in the open interval ``(low, high)``, or raise ProblemError naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)) or not (
            low < value < high):
        raise ProblemError(f"{name} must be a number in ({low:g}, {high:g}), got {value!r}")
    return float(value)


def _shape_text(shape) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation now (Linux ``MemAvailable``), None when unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def fits_in_memory(nbytes: int, what: str, hint: str) -> None:
    """Refuse (ProblemError, with ``hint``) ``nbytes`` for ``what`` beyond half the available memory.

    A run that the kernel would kill later is an error now.
    """
    if nbytes < 1 << 26:  # 64 MiB: not worth reading /proc at every call
        return
    free = available_memory()
    if free is not None and nbytes > free // 2:
        raise ProblemError(f"{what} would need {nbytes / 2**30:.3g} GiB, more than half the memory available "
                           f"({free / 2**30:.3g} GiB); {hint}")
