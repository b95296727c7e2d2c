r"""Three numba building blocks of the compiled loops: borrowed views, model results into work arrays, stack arrays.

**Borrowed views** — no reference counting inside a step.

numba counts references to every array it holds, with an *atomic* increment or
decrement (``lock inc`` / ``lock dec``, 3–7 ns each here) whenever an array is
bound to a variable and released — also when an inlined function binds its
arguments. numba's pruning pass removes the pairs only within a basic block or
a simple diamond, so a step that unpacks named tuples and calls inlined
providers in loops with early exits keeps dozens of them per Newton iteration:
34 % of the drill loop's time (``perf``, 2026-12-17). In a batch on threads the
counts of arrays shared by all members are moreover written by every core at
once, and the cache line they live on travels between the cores.

:func:`borrowed` returns the same arrays (same data, shape, strides, type) with
no owner (a null ``meminfo``): their increments and decrements are a null test.
That is sound only while the owner outlives the view, so a loop borrows **its
own arguments** — the caller holds those for the whole call — and never an
array it allocated itself (numba frees a local as soon as its last use has
passed). The views must not be returned or stored in an array that outlives
the call.

**Model results into work arrays** — :func:`fill`. A model function may return
an array or a tuple (a tuple of rows for a matrix). A numba function that
returns a tuple allocates nothing, where each ``np.empty`` result costs an
allocation and a free (≈ 40 ns each in the drill's loop, 4 per Newton
iteration). :func:`fill` copies either into the loop's work array and reports
a size mismatch, so a short result is never read past its end.

**Scratch arrays in registers** — :func:`stack_array`. An array passed in (the
work arrays) lives in memory LLVM must assume any store may alias: every value
of a Newton iteration — ``f``, ``∂f/∂x``, the 3×3 system, its solution, the
one-step problem, the new iterate — is stored and loaded again on the
iteration's dependency chain. An array of a compile-time constant shape
allocated *in the compiled function's stack frame* and only ever indexed at
constant positions (loops over compile-time constant dimensions, unrolled) is
promoted by LLVM to registers. A stand-alone drill step written with work arrays
measured 124–141 ns, with stack arrays 81 ns (67 without the library's checks;
written with scalars: 49–53 ns). The
promotion needs every access at a constant index and no pointer passed to a
function that is not inlined; an array that escapes stays correct, in memory.
Stack memory dies with the call: such an array must not be returned or kept.
"""

from __future__ import annotations

import numpy as np
from numba.core import cgutils, types
from numba.extending import intrinsic, overload


def _strip(context, builder, ty, value):
    """``value`` of numba type ``ty`` with every array in it (recursively through tuples) unowned."""
    if isinstance(ty, types.Array):
        ary = context.make_array(ty)(context, builder, value=value)
        ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
        ary.parent = cgutils.get_null_value(ary.parent.type)
        return ary._getvalue()
    if isinstance(ty, types.BaseTuple):
        for i, item in enumerate(ty):
            part = _strip(context, builder, item, builder.extract_value(value, i))
            value = builder.insert_value(value, part, i)
        return value
    return value


@intrinsic
def stack_array(typingctx, like, rows, cols):
    """A C-contiguous ``rows × cols`` array of ``like``'s dtype in the calling function's stack frame.

    ``cols = 0``: a vector of ``rows`` items. ``rows`` and ``cols`` must be compile-time constants
    (literal integers, or module constants numba freezes); uninitialised; valid until the function that
    the call is compiled into (after inlining) returns (see the module docstring).
    """
    if not (isinstance(like, types.Array) and isinstance(rows, types.IntegerLiteral)
            and isinstance(cols, types.IntegerLiteral)):
        return None
    R, C = rows.literal_value, cols.literal_value
    if R < 0 or C < 0:
        return None
    arrty = types.Array(like.dtype, 1 if C == 0 else 2, "C")

    def codegen(context, builder, signature, args):
        item = context.get_abi_sizeof(context.get_data_type(like.dtype))
        data = cgutils.alloca_once(builder, context.get_data_type(like.dtype), size=max(1, R * max(C, 1)))
        ary = context.make_array(arrty)(context, builder)
        const = lambda v: context.get_constant(types.intp, v)  # noqa: E731
        if C == 0:
            shape, strides = [const(R)], [const(item)]
        else:
            shape, strides = [const(R), const(C)], [const(C * item), const(item)]
        context.populate_array(ary, data=data, shape=shape, strides=strides, itemsize=const(item), meminfo=None)
        return ary._getvalue()

    return arrty(like, rows, cols), codegen


@intrinsic
def borrowed(typingctx, obj):
    """``obj`` (an array, or a tuple or named tuple holding arrays) as views that own nothing.

    For the loop's own arguments only (see the module docstring).
    """
    if not (isinstance(obj, types.Array) or isinstance(obj, types.BaseTuple)):
        return None

    def codegen(context, builder, signature, args):
        return _strip(context, builder, signature.args[0], args[0])

    return obj(obj), codegen



def fill(value, out):
    """Copy a model function's result into the work array ``out``; ``False`` when the sizes differ.

    ``value`` is an array or a tuple (a tuple of rows for a matrix): a numba function that returns a
    tuple allocates nothing, the array of an ``np.empty`` costs ≈ 40 ns per call in the loop. Into a
    matrix with one row or one column a flat array or tuple fills in order, as ``np.atleast_2d`` /
    ``reshape(n, -1)`` read it in the numpy loop. (Pure Python here; compiled by the overload below.)
    """
    flat = np.asarray(value, dtype=float)
    if flat.size != out.size or (flat.ndim == 2 and flat.shape != out.shape) or (
            flat.ndim == 1 and out.ndim == 2 and min(out.shape) != 1):
        return False
    out[...] = flat.reshape(out.shape)
    return True


def _fill_source(value, out) -> str | None:
    """Source text of a ``fill`` specialised to the types: the tuple's items unrolled, arrays in loops."""
    body = ["def impl(value, out):"]
    if isinstance(value, types.Array):
        if value.ndim == out.ndim:
            body += ["    for d in range(value.ndim):",
                     "        if value.shape[d] != out.shape[d]:",
                     "            return False"]
            if out.ndim == 1:
                body += ["    for i in range(out.shape[0]):", "        out[i] = value[i]"]
            else:
                body += ["    for i in range(out.shape[0]):", "        for j in range(out.shape[1]):",
                         "            out[i, j] = value[i, j]"]
        elif value.ndim == 1 and out.ndim == 2:
            body += ["    if min(out.shape[0], out.shape[1]) != 1 or value.shape[0] != out.shape[0] * out.shape[1]:",
                     "        return False",
                     "    for i in range(value.shape[0]):",
                     "        out[i // out.shape[1], i % out.shape[1]] = value[i]"]
        else:
            return None
        return "\n".join(body + ["    return True"])
    if not isinstance(value, types.BaseTuple):
        return None
    rows = [item for item in value]
    nested = [isinstance(r, types.BaseTuple) for r in rows]
    if out.ndim == 1 and not any(nested):
        body += [f"    if out.shape[0] != {len(rows)}:", "        return False"]
        body += [f"    out[{i}] = value[{i}]" for i in range(len(rows))]
    elif out.ndim == 2 and rows and all(nested):
        widths = {len(r) for r in rows}
        if len(widths) != 1:
            return "def impl(value, out):\n    return False"
        body += [f"    if out.shape[0] != {len(rows)} or out.shape[1] != {widths.pop()}:", "        return False"]
        body += [f"    out[{i}, {j}] = value[{i}][{j}]" for i, r in enumerate(rows) for j in range(len(r))]
    elif out.ndim == 2 and not any(nested):
        L = len(rows)
        body += [f"    if min(out.shape[0], out.shape[1]) != 1 or out.shape[0] * out.shape[1] != {L}:",
                 "        return False"]
        body += [f"    out[{i} // out.shape[1], {i} % out.shape[1]] = value[{i}]" for i in range(L)]
    else:
        return None
    return "\n".join(body + ["    return True"])


@overload(fill)
def _fill_overload(value, out):
    if not isinstance(out, types.Array) or out.ndim not in (1, 2):
        return None
    src = _fill_source(value, out)
    if src is None:
        return None
    scope: dict = {}
    exec(src, scope)  # noqa: S102 - generated from the numba types above, no user text
    return scope["impl"]


def fill_flat(value, out):
    """Copy a number, array (any shape) or flat tuple of ``out``'s size into the 1-D ``out``, in order.

    The rule an input ``a(t)``, ``e(t)`` is read by, ``np.asarray(value).reshape(-1)`` (a scalar, a column,
    a row); ``False`` when the size differs. (Pure Python here; compiled by the overload below.)
    """
    flat = np.asarray(value, dtype=float).reshape(-1)
    if flat.size != out.size:
        return False
    out[:] = flat
    return True


@overload(fill_flat)
def _fill_flat_overload(value, out):
    if not (isinstance(out, types.Array) and out.ndim == 1):
        return None
    if isinstance(value, types.Number):
        def number(value, out):
            if out.shape[0] != 1:
                return False
            out[0] = value
            return True
        return number
    if isinstance(value, types.Array):
        def array(value, out):
            if value.size != out.shape[0]:
                return False
            i = 0
            for v in np.nditer(value):
                out[i] = v.item()
                i += 1
            return True
        return array
    if isinstance(value, types.BaseTuple) and all(isinstance(item, types.Number) for item in value):
        L = len(value)
        src = "\n".join(["def impl(value, out):", f"    if out.shape[0] != {L}:", "        return False"]
                        + [f"    out[{i}] = value[{i}]" for i in range(L)] + ["    return True"])
        scope: dict = {}
        exec(src, scope)  # noqa: S102 - generated from the tuple's length, no user text
        return scope["impl"]
    return None
