"""Native solvers that cannot stop themselves, run in a worker process that is killed at the time limit.

Some solvers loop in native code that neither honours a time limit nor lets
Python's ``KeyboardInterrupt`` through (HiGHS' QP solver through qpsolvers, on a
badly scaled 2 × 2 box QP, runs for minutes). A backend whose class says
``isolate = True`` and that is given ``time_limit=`` runs its ``_prepare`` and
``_solve`` here instead, in **one persistent worker process** (``python -m
nonsmooth.backends._isolated``), not in a new interpreter per solve:

* the parent sends length-prefixed pickles over the worker's stdin/stdout and waits
  for the answer with ``select`` until the deadline; past it (or on Ctrl-C) the worker
  is killed (SIGKILL: native code cannot ignore it) and a fresh one is started on the
  next solve, which re-sends the prepared problems it needs;
* the worker keeps each prepared state (factorizations, solver objects) under a key,
  so a step loop pays one round trip per solve (≈0.1 ms, see
  ``scripts/bench_onestep.py --isolation``) and one interpreter start per worker (≈0.3 s
  plus the solver's import, given its own :data:`STARTUP_TIMEOUT`);
* the worker's file descriptor 1 is pointed at its standard error, so solver banners
  never corrupt the protocol; it ignores SIGINT (the parent decides), and exits when
  its stdin closes (the parent went away);
* a worker that dies (a segfault in the solver) is a failed solve, not a crashed program.

Verification (the residual, the status) stays in the parent, as for every backend.
Not available where ``select`` cannot wait on pipes (Windows): there the backend runs
in-process and the time limit is checked after the call.
"""

from __future__ import annotations

import atexit
import itertools
import os
import pickle
import struct
import subprocess
import sys
import threading
import time
import weakref
from collections import OrderedDict

import numpy as np

#: Seconds allowed for starting a worker and importing a backend's solver package in it.
STARTUP_TIMEOUT = 60.0
#: Prepared states a worker keeps (least recently used dropped first; the parent re-sends on demand).
WORKER_CACHE_SIZE = 64

_HEADER = struct.Struct("!Q")
SUPPORTED = os.name == "posix"


class TimeLimitReached(Exception):
    """No answer from the worker before the deadline; the worker was killed."""


class WorkerDied(Exception):
    """The worker process ended (a crash in native code) before answering."""


# -- parent side ------------------------------------------------------------------------------------------


class Worker:
    """One worker process, started on demand, replaced after a timeout or a crash."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None
        self.generation = 0
        self.lock = threading.RLock()
        self.loaded: set = set()
        self.forget: list = []
        self.starts = 0

    # process management
    def _start(self) -> None:
        pkg_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env = dict(os.environ)
        env["PYTHONPATH"] = pkg_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.proc = subprocess.Popen([sys.executable, "-m", "nonsmooth.backends._isolated"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, bufsize=0, env=env, close_fds=True)
        self.generation += 1
        self.starts += 1
        self.loaded = set()
        self.forget = []

    def kill(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        try:
            proc.kill()
        except OSError:  # pragma: no cover - already gone
            pass
        proc.wait()
        for stream in (proc.stdin, proc.stdout):
            try:
                stream.close()
            except OSError:  # pragma: no cover
                pass

    def close(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        try:
            proc.stdin.close()
            proc.wait(timeout=2.0)
        except (OSError, subprocess.TimeoutExpired):
            proc.kill()
            proc.wait()
        proc.stdout.close()

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    # messages
    def _send(self, obj) -> None:
        data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        self.proc.stdin.write(_HEADER.pack(len(data)) + data)

    def _read_exact(self, n: int, deadline: float) -> bytes:
        import select

        fd = self.proc.stdout.fileno()
        chunks, got = [], 0
        while got < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeLimitReached
            ready, _, _ = select.select([fd], [], [], left)
            if not ready:
                raise TimeLimitReached
            chunk = os.read(fd, n - got)
            if not chunk:
                raise WorkerDied
            chunks.append(chunk)
            got += len(chunk)
        return b"".join(chunks)

    def call(self, request, timeout: float):
        """Send ``request`` and return the worker's answer within ``timeout`` seconds (else kill it)."""
        deadline = time.monotonic() + timeout
        try:
            if self.forget:
                request = (*request[:1], self.forget, *request[1:])
                self.forget = []
            else:
                request = (*request[:1], (), *request[1:])
            self._send(request)
            (size,) = _HEADER.unpack(self._read_exact(_HEADER.size, deadline))
            return pickle.loads(self._read_exact(size, deadline))
        except TimeLimitReached:
            self.kill()
            raise
        except (WorkerDied, BrokenPipeError, OSError, EOFError) as exc:
            code = self.proc.poll() if self.proc is not None else None
            self.kill()
            raise WorkerDied(f"the solver's worker process ended (exit code {code})") from exc
        except BaseException:  # KeyboardInterrupt while waiting: the worker's state is unknown
            self.kill()
            raise

    def ensure(self, spec) -> None:
        """A running worker that has built the backend ``spec`` (and imported its packages)."""
        if not self.alive:
            self.kill()
            self._start()
        if spec not in self.loaded:
            answer = self.call(("load", spec), STARTUP_TIMEOUT)
            if answer[0] != "ok":
                raise RuntimeError(answer[1])
            self.loaded.add(spec)


_WORKER: Worker | None = None


def worker() -> Worker:
    global _WORKER
    if _WORKER is None:
        _WORKER = Worker()
        atexit.register(_WORKER.close)
    return _WORKER


_KEYS = itertools.count(1)


def backend_spec(backend) -> bytes:
    """How the worker rebuilds ``backend``: its registry name (or class) and options, pickled."""
    import dataclasses
    import types

    from . import QPSOLVERS_PREFIX, REGISTRY

    name = backend.name
    ref = name if (name in REGISTRY or name.startswith(QPSOLVERS_PREFIX)) else type(backend)
    opts = {}
    for f in dataclasses.fields(backend.options):
        value = getattr(backend.options, f.name)
        opts[f.name] = dict(value) if isinstance(value, types.MappingProxyType) else value
    return pickle.dumps((ref, opts), protocol=pickle.HIGHEST_PROTOCOL)


class RemotePrepared:
    """``_prepare``/``_solve`` of one backend on one problem, run in the worker under a time limit."""

    def __init__(self, backend, problem, time_limit: float) -> None:
        self.spec = backend_spec(backend)
        self.key = next(_KEYS)
        self.arrays = (problem.M, problem.lb, problem.ub)
        self.time_limit = float(time_limit)
        self.generation = -1
        w = worker()
        weakref.finalize(self, _forget, self.key)
        with w.lock:
            self._prepare(w)

    def _prepare(self, w: Worker) -> None:
        w.ensure(self.spec)
        answer = w.call(("prepare", self.key, self.spec, *self.arrays), self.time_limit)
        if answer[0] != "ok":
            raise RuntimeError(answer[1])
        self.generation = w.generation

    def solve(self, q, z0):
        """The backend's RawSolution fields ``(z, status, iterations, message, solutions, extras)``."""
        w = worker()
        with w.lock:
            for _ in range(2):
                if self.generation != w.generation or not w.alive:
                    self._prepare(w)
                answer = w.call(("solve", self.key, q, z0), self.time_limit)
                if answer[0] == "unknown":  # evicted from the worker's cache: prepare again
                    self.generation = -1
                    continue
                if answer[0] != "ok":
                    raise RuntimeError(answer[1])
                return answer[1]
        raise RuntimeError("the worker lost the prepared problem twice")  # pragma: no cover


def _forget(key) -> None:
    w = _WORKER
    if w is not None and w.alive:
        w.forget.append(key)


# -- worker side ------------------------------------------------------------------------------------------


def _serve() -> None:  # pragma: no cover - runs in the worker process (exercised by the tests through it)
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    proto_out = os.fdopen(os.dup(1), "wb", buffering=0)
    os.dup2(2, 1)  # native banners (HiGHS) go to stderr, never into the protocol
    sys.stdout = sys.stderr
    proto_in = os.fdopen(os.dup(0), "rb", buffering=0)

    from ..onestep import BoxVI

    backends: dict = {}
    states: OrderedDict = OrderedDict()

    def backend_for(spec):
        if spec not in backends:
            import importlib

            from . import get_backend

            ref, opts = pickle.loads(spec)
            backend = get_backend(ref, **opts) if isinstance(ref, str) else ref(**opts)
            for module in type(backend).requires:
                importlib.import_module(module)
            backends[spec] = backend
        return backends[spec]

    def read_exact(n):
        buf = b""
        while len(buf) < n:
            chunk = proto_in.read(n - len(buf))
            if not chunk:
                return None
            buf += chunk
        return buf

    while True:
        head = read_exact(_HEADER.size)
        if head is None:
            return
        body = read_exact(_HEADER.unpack(head)[0])
        if body is None:
            return
        request = pickle.loads(body)
        kind, forget = request[0], request[1]
        for key in forget:
            states.pop(key, None)
        try:
            if kind == "load":
                backend_for(request[2])
                answer = ("ok",)
            elif kind == "prepare":
                key, spec, M, lb, ub = request[2:]
                backend = backend_for(spec)
                problem = BoxVI(M, np.zeros(M.shape[0]), lb, ub)
                states[key] = (backend, problem, backend._prepare(problem))
                while len(states) > WORKER_CACHE_SIZE:
                    states.popitem(last=False)
                answer = ("ok",)
            elif kind == "solve":
                key, q, z0 = request[2:]
                if key not in states:
                    answer = ("unknown",)
                else:
                    states.move_to_end(key)
                    backend, problem, state = states[key]
                    raw = backend._solve(state, problem.with_q(q), z0)
                    answer = ("ok", (raw.z, raw.status, raw.iterations, raw.message, raw.solutions, raw.extras))
            else:
                answer = ("error", f"unknown request {kind!r}")
        except Exception as exc:
            answer = ("error", f"{type(exc).__name__}: {exc}")
        try:
            data = pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:
            data = pickle.dumps(("error", f"unpicklable answer: {exc}"))
        proto_out.write(_HEADER.pack(len(data)) + data)


if __name__ == "__main__":  # pragma: no cover
    _serve()
