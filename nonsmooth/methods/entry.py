r"""The step's system-independent kernels as C entry points, compiled once per machine apart from the loops.

numba compiles a jitted function together with every jitted function it calls: their code is linked
into the caller's library and optimised and code-generated again with it. Four kernels of a step do
not depend on the system — Lemke's method on the box VI (:func:`~nonsmooth.methods.kernels.lemke_box`,
with the reduction to an LCP), a mode's affine map (:func:`~nonsmooth.methods.kernels.mode_operator`),
the scalar step's branch points and mode policy (:func:`~nonsmooth.methods.kernels.scalar_branches`)
and elimination with pivoting (:func:`~nonsmooth.methods.kernels.gauss_solve_inplace`) — yet each was
compiled again inside every loop that calls it (Lemke's chain ≈ 4.5 s of the two-mass loop's 12–14 s).

Here each is a ``numba.cfunc`` of C arguments (data pointers, scalars, sizes: :data:`LEMKE_BOX`,
:data:`MODE_OPERATOR`, :data:`SCALAR_BRANCHES`, :data:`GAUSS`), compiled once per machine into numba's
cache. A loop calls one through its ``_far`` function (:func:`lemke_box_far`, …), whose compiled form
loads the entry's address from a C variable (``nonsmooth_<name>_entry``, declared in the loop's code
and defined here by ``llvmlite.binding.add_symbol``: an address resolved when a loop is linked or
loaded from the cache, never a constant of the cached code) and calls it. A loop's compile therefore
neither types nor code-generates them. Where the entries a loop calls (:func:`used_by`) are not in the
cache yet, :func:`start` compiles them in a second process while this one compiles the loop (the
machines here have two cores), and :func:`ensure` loads them before the loop runs. A variable still
empty makes the call return the entry's ``missing`` value — the step then fails (no solution, a
singular matrix), never calls through a null pointer.

First compiles, each process with an empty cache, alternated with the code before (docs/performance.md):
the two-mass system (general ``m > 1`` LTI loop) 11.8 / 12.2 → 7.1 / 7.2 s, the diode bridge 8.9 → 7.1 s,
the drill 9.3 / 10.2 → 7.7 / 7.6 s, a nonlinear ``m = 2`` system 17.0 / 17.2 → 9.8 / 9.9 s.

From Python (the numpy reference loop) the ``_far`` functions call the kernels themselves: one source.
The entries are named by the digest of :data:`SOURCES` (numba keys a cache on the cached function's own
file only), so a change in the kernels compiles new entries instead of loading stale ones.
"""

from __future__ import annotations

import ctypes
import os
import subprocess
import sys
import threading
import types as pytypes
import warnings

import numba
import numpy as np
from llvmlite import binding as llvm
from llvmlite import ir
from numba import carray, types
from numba.core import cgutils, sigutils
from numba.core.caching import NullCache
from numba.core.ccallback import CFunc
from numba.extending import intrinsic, overload

from . import kernels
from .compiling import sources_digest

#: Source files whose change must recompile the entries: this one, the kernels, Lemke's module.
SOURCES = (__file__, kernels.__file__, sys.modules[kernels.lemke_kernel.__module__].__file__)


def _digest() -> str:
    """The hash of :data:`SOURCES` (:func:`~nonsmooth.methods.compiling.sources_digest`), 20 hex digits."""
    return sources_digest(SOURCES).hex()[:20]


def _caller(symbol: str, missing: int, out: bool = False):
    """A numba intrinsic ``call(args) → int64``: the C function whose address is in ``symbol``, on ``args``.

    ``args`` is a tuple of C-contiguous arrays (passed as their data pointers), floats (as ``double``) and
    integers or booleans (as ``int64``), in the entry's order; ``missing`` is returned when the variable
    holds no address. With ``out``, a pointer to a ``double`` in the caller's frame is passed last and
    ``call`` returns ``(int64, float64)``: the result and that double (NaN when missing).
    """

    @intrinsic
    def call(typingctx, args):
        if not isinstance(args, types.BaseTuple):
            return None
        for a in args:
            if isinstance(a, types.Array) and a.layout != "C":
                return None
            if not isinstance(a, (types.Array, types.Integer, types.Boolean, types.Float)):
                return None

        def codegen(context, builder, signature, llargs):
            i64 = ir.IntType(64)
            values = cgutils.unpack_tuple(builder, llargs[0], len(args))
            c_args = [context.make_array(ty)(context, builder, v).data if isinstance(ty, types.Array)
                      else context.cast(builder, v, ty, types.float64 if isinstance(ty, types.Float) else types.int64)
                      for ty, v in zip(args, values)]
            if out:
                extra = cgutils.alloca_once_value(builder, ir.Constant(ir.DoubleType(), float("nan")))
                c_args.append(extra)
            fnty = ir.FunctionType(i64, [a.type for a in c_args])
            cell = builder.module.globals.get(symbol)
            if cell is None:
                cell = ir.GlobalVariable(builder.module, fnty.as_pointer(), name=symbol)
            fptr = builder.bitcast(builder.load(cell), fnty.as_pointer())
            result = cgutils.alloca_once_value(builder, i64(missing))
            with builder.if_then(builder.not_(cgutils.is_null(builder, fptr)), likely=True):
                builder.store(builder.call(fptr, c_args), result)
            if not out:
                return builder.load(result)
            return context.make_tuple(builder, signature.return_type, [builder.load(result), builder.load(extra)])

        return (types.Tuple((types.int64, types.float64)) if out else types.int64)(args), codegen

    return call


class Entry:
    """One C entry point: its body (of C arguments), its C signature, the variable a loop reads its address from."""

    def __init__(self, name: str, body, signature, missing: int, out: bool = False):
        self.name, self.body, self.signature, self.missing = name, body, signature, missing
        self.symbol = f"nonsmooth_{name}_entry"
        self.cell = ctypes.c_void_p(0)
        llvm.add_symbol(self.symbol, ctypes.addressof(self.cell))
        self.call = _caller(self.symbol, missing, out)
        self.cfunc: CFunc | None = None
        self.origin = ""

    def __repr__(self):
        return f"Entry({self.name!r}, loaded={self.cfunc is not None}, origin={self.origin!r})"

    def new_cfunc(self) -> CFunc:
        """numba's ``CFunc`` of the body (not compiled), named by :func:`_digest`, caching where numba can."""
        fn = pytypes.FunctionType(self.body.__code__, self.body.__globals__, self.name)
        fn.__qualname__ = f"{self.name}_entry__{_digest()}"
        cf = CFunc(fn, sigutils.normalize_signature(self.signature), locals={}, options={})
        try:
            cf.enable_caching()
        except RuntimeError:  # numba found no writable cache directory: compiled in every process
            pass
        return cf

    def load(self, compile_here: bool, origin: str) -> bool:
        """Load from the cache (or compile here, with ``compile_here``); whether the entry is loaded."""
        if self.cfunc is not None:
            return True
        cf = self.new_cfunc()
        if not compile_here and cf._cache.load_overload(cf._sig, cf._targetdescr.target_context) is None:
            return False
        cf.compile()  # from the cache when it is there (numba's CFunc.compile)
        self.cfunc, self.cell.value = cf, cf.address
        self.origin = "cache" if compile_here and cf.cache_hits else origin
        return True

    def address(self) -> int:
        """The loaded entry's address (0 when not loaded)."""
        return self.cell.value or 0


#: The kernels inlined into the entries' bodies: one library each, code-generated once (the second process's
#: compile of the first two 7.8 → 6.4 s).
_lemke_box, _mode_operator, _scalar_branches, _gauss_solve_inplace = (
    numba.njit(inline="always")(fn.py_func) for fn in (kernels.lemke_box, kernels.mode_operator,
                                                        kernels.scalar_branches, kernels.gauss_solve_inplace))
_F8P, _I8P, _I1P = types.CPointer(types.float64), types.CPointer(types.int64), types.CPointer(types.int8)
#: Returned by the compiled :func:`lemke_box_far` when its entry is not loaded: not one of Lemke's codes.
ENTRY_MISSING = 15
#: :data:`LEMKE_BOX` returns ``pivots · CODE_SPAN + code`` (Lemke's codes are below it).
CODE_SPAN = 16


def _lemke_box_body(M_p, q_p, lb_p, ub_p, lcp_p, index_p, z_p, m, lcp_len, constant):
    """``lemke_box`` on the arrays at these addresses, ``z`` written to ``z_p`` when solved: ``pivots·16 + code``."""
    z, code, pivots = _lemke_box(carray(M_p, (m, m)), carray(q_p, m), carray(lb_p, m), carray(ub_p, m),
                                       carray(lcp_p, lcp_len), carray(index_p, 1 + 2 * m), constant != 0)
    if code == 0:
        z_out = carray(z_p, m)
        for j in range(m):
            z_out[j] = z[j]
    return pivots * CODE_SPAN + code


def _mode_operator_body(M_p, lb_p, ub_p, guess_p, Z_p, z0_p, idx_p, A_p, R_p, m):
    """``mode_operator`` on the arrays at these addresses: 1 when built, 0 when the mode cannot hold."""
    built = _mode_operator(carray(M_p, (m, m)), carray(lb_p, m), carray(ub_p, m), carray(guess_p, m),
                                  carray(Z_p, (m, m)), carray(z0_p, m), carray(idx_p, m), carray(A_p, (m, m)),
                                  carray(R_p, (m, m + 1)))
    return 1 if built else 0


def _scalar_branches_body(M, q, lb, ub, slb, sub, prev_z, prev_mode, first, scale, z_p):
    """``scalar_branches``: the count of branch points, the one kept written to ``z_p``."""
    count, z = _scalar_branches(M, q, lb, ub, slb, sub, prev_z, np.int8(prev_mode), first != 0, scale)
    z_p[0] = z
    return count


def _gauss_solve_body(LU_p, X_p, n, r):
    """``gauss_solve_inplace`` on the ``n × n`` and ``n × r`` arrays at these addresses: 1 when solved, else 0."""
    return 1 if _gauss_solve_inplace(carray(LU_p, (n, n)), carray(X_p, (n, r))) else 0


#: Lemke on the box VI (:func:`~nonsmooth.methods.kernels.lemke_box`).
LEMKE_BOX = Entry("lemke_box", _lemke_box_body, types.int64(*[_F8P] * 5, _I8P, _F8P, *[types.int64] * 3),
                  ENTRY_MISSING)
#: A mode's affine map (:func:`~nonsmooth.methods.kernels.mode_operator`); 0 (not built) when missing.
MODE_OPERATOR = Entry("mode_operator", _mode_operator_body,
                      types.int64(*[_F8P] * 3, _I1P, _F8P, _F8P, _I8P, _F8P, _F8P, types.int64), 0)
#: The scalar step's branch points and mode policy (:func:`~nonsmooth.methods.kernels.scalar_branches`);
#: count 0 (no solution) when missing.
SCALAR_BRANCHES = Entry("scalar_branches", _scalar_branches_body,
                        types.int64(*[types.float64] * 7, types.int64, types.int64, types.float64, _F8P), 0, out=True)
#: Elimination with partial pivoting (:func:`~nonsmooth.methods.kernels.gauss_solve_inplace`); 0 (singular)
#: when missing.
GAUSS = Entry("gauss_solve", _gauss_solve_body, types.int64(_F8P, _F8P, types.int64, types.int64), 0)
ENTRIES = (LEMKE_BOX, MODE_OPERATOR, SCALAR_BRANCHES, GAUSS)


def used_by(scalar: bool, linear: bool) -> tuple:
    """The entries a loop calls: its scalar or its ``m > 1`` solve's, and for Newton steps the elimination."""
    solve = (SCALAR_BRANCHES,) if scalar else (LEMKE_BOX, MODE_OPERATOR)
    return solve if linear else solve + (GAUSS,)


_BUILDER: list = []  # (the second process, the entries it compiles) while it runs
_LOCK = threading.RLock()  # start and ensure from several threads: one second process, one load per entry
#: What the second process runs (the entries' names follow as its arguments).
_BUILD_CODE = "import sys; from nonsmooth.methods import entry; entry.ensure(entry.named(sys.argv[1:]))"
#: Seconds :func:`ensure` waits for the second process before compiling the entries itself.
BUILD_TIMEOUT = 600.0


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def named(names) -> tuple:
    """The entries of these names."""
    by_name = {e.name: e for e in ENTRIES}
    return tuple(by_name[name] for name in names)


def _all_loaded(entries, compile_here: bool, origin: str) -> bool:
    return all([e.load(compile_here, origin) for e in entries])  # a list: every entry tried


def start(entries=ENTRIES) -> None:
    """Have ``entries`` compiled: loaded from the cache when they are there, else compiled in a second process.

    The second process (this interpreter running ``entry.ensure``, with numba's cache directory and this
    package on its path) runs while this one compiles a loop; :func:`ensure` waits for it. With one core,
    or no cache to share, nothing is started and :func:`ensure` compiles the entries here.
    """
    with _LOCK:
        if _BUILDER or _all_loaded(entries, compile_here=False, origin="cache"):
            return
        if _cores() < 2 or getattr(sys, "frozen", False) or isinstance(LEMKE_BOX.new_cfunc()._cache, NullCache):
            return  # (a frozen application's executable is not an interpreter)
        _start_builder(entries)


def _start_builder(entries) -> None:
    import nonsmooth

    env = dict(os.environ)
    root = os.path.dirname(os.path.dirname(os.path.abspath(nonsmooth.__file__)))
    env["PYTHONPATH"] = os.pathsep.join([root] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    if numba.config.CACHE_DIR:
        env["NUMBA_CACHE_DIR"] = numba.config.CACHE_DIR
    try:
        _BUILDER.append((subprocess.Popen([sys.executable, "-c", _BUILD_CODE, *(e.name for e in entries)], env=env,
                                          stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.PIPE, text=True), set(entries)))
    except OSError:  # no process could be started: ensure() compiles here
        pass


def ensure(entries=ENTRIES) -> None:
    """Load ``entries``: as the second process compiled them, from the cache, or compiled here.

    When the second process fails (or takes over :data:`BUILD_TIMEOUT`), the entries are compiled here and
    a ``RuntimeWarning`` says why.
    """
    with _LOCK:
        _ensure(entries)


def _ensure(entries) -> None:
    if _BUILDER:
        proc, building = _BUILDER.pop()
        try:
            _, err = proc.communicate(timeout=BUILD_TIMEOUT)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            err = f"no result after {BUILD_TIMEOUT:g} s"
        if proc.returncode == 0 and _all_loaded(entries, compile_here=False, origin="second process"):
            return
        if proc.returncode == 0 and not building >= set(entries):  # another thread's start, for other entries
            _all_loaded(entries, compile_here=True, origin="this process")
            return
        if proc.returncode == 0:  # it compiled them, for a target or numba configuration not this process's
            why = "it finished, but this process could not load from the cache what it compiled"
        else:
            tail = (err or "").strip().splitlines()[-3:]
            why = f"exit code {proc.returncode}: {' | '.join(tail) or 'no message'}"
        warnings.warn("the step kernels' entry points (nonsmooth.methods.entry) were not compiled by the second "
                      f"process ({why}); compiling them in this process", RuntimeWarning, stacklevel=3)
    _all_loaded(entries, compile_here=True, origin="this process")


def origin(entries=ENTRIES) -> str:
    """How this process obtained ``entries``: ``""`` (not yet), ``"cache"``, ``"second process"``, ``"this process"``.

    Joined by ``" + "`` when they came different ways (one was cached, another not).
    """
    return " + ".join(dict.fromkeys(e.origin for e in entries))


def _contiguous(*arrays) -> bool:
    return all(isinstance(a, types.Array) and a.layout == "C" for a in arrays)


def lemke_box_far(M, q, lb, ub, lcp, lcp_index, constant, z):
    """:func:`~nonsmooth.methods.kernels.lemke_box`, ``z`` written into ``z`` when solved: ``(code, pivots)``.

    Compiled, it calls :data:`LEMKE_BOX` (code :data:`ENTRY_MISSING` when not loaded; arrays that are not
    C-contiguous call the kernel itself, compiled with the caller); from Python, the kernel.
    """
    zz, code, pivots = kernels.lemke_box(M, q, lb, ub, lcp, lcp_index, constant)
    if code == 0:
        z[:] = zz
    return code, pivots


@overload(lemke_box_far, jit_options={"cache": True})
def _lemke_box_far_compiled(M, q, lb, ub, lcp, lcp_index, constant, z):
    if not _contiguous(M, q, lb, ub, lcp, lcp_index, z):
        return lemke_box_far
    call = LEMKE_BOX.call

    def far(M, q, lb, ub, lcp, lcp_index, constant, z):
        packed = call((M, q, lb, ub, lcp, lcp_index, z, q.shape[0], lcp.shape[0], constant))
        return packed % CODE_SPAN, packed // CODE_SPAN

    return far


def mode_operator_far(M, lb, ub, guess, Z, z0, idx, A, R):
    """:func:`~nonsmooth.methods.kernels.mode_operator` (compiled: through :data:`MODE_OPERATOR`, as above)."""
    return kernels.mode_operator(M, lb, ub, guess, Z, z0, idx, A, R)


@overload(mode_operator_far, jit_options={"cache": True})
def _mode_operator_far_compiled(M, lb, ub, guess, Z, z0, idx, A, R):
    if not _contiguous(M, lb, ub, guess, Z, z0, idx, A, R) or guess.dtype != types.int8:
        return mode_operator_far
    call = MODE_OPERATOR.call

    def far(M, lb, ub, guess, Z, z0, idx, A, R):
        return call((M, lb, ub, guess, Z, z0, idx, A, R, lb.shape[0])) != 0

    return far


def scalar_branches_far(M, q, lb, ub, slb, sub, prev_z, prev_mode, first, scale):
    """:func:`~nonsmooth.methods.kernels.scalar_branches` (compiled: through :data:`SCALAR_BRANCHES`)."""
    return kernels.scalar_branches(M, q, lb, ub, slb, sub, prev_z, prev_mode, first, scale)


@overload(scalar_branches_far, jit_options={"cache": True})
def _scalar_branches_far_compiled(M, q, lb, ub, slb, sub, prev_z, prev_mode, first, scale):
    call = SCALAR_BRANCHES.call

    def far(M, q, lb, ub, slb, sub, prev_z, prev_mode, first, scale):
        return call((M, q, lb, ub, slb, sub, prev_z, prev_mode, first, scale))

    return far


def gauss_solve_far(LU, X):
    """:func:`~nonsmooth.methods.kernels.gauss_solve_inplace` (compiled: through :data:`GAUSS`)."""
    return kernels.gauss_solve_inplace(LU, X)


@overload(gauss_solve_far, jit_options={"cache": True})
def _gauss_solve_far_compiled(LU, X):
    if not _contiguous(LU, X) or LU.dtype != types.float64 or X.dtype != types.float64:
        return gauss_solve_far
    call = GAUSS.call

    def far(LU, X):
        return call((LU, X, LU.shape[0], X.shape[1])) != 0

    return far
