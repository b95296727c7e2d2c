"""The ``nonsmooth`` command line (also ``python -m nonsmooth``).

::

    nonsmooth list                          registered problems
    nonsmooth show NAME                     equations, parameters and defaults, reference
    nonsmooth simulate NAME [options]       simulate and print a summary
    nonsmooth backends                      one-step backends: installed?, what they accept
    nonsmooth compare NAME [options]        every backend on one problem, one table
    nonsmooth sweep NAME --grid k=a:b:n     a problem over a parameter grid in batches (--store resumes,
                                            --scheduler runs on Dask, --plot draws the region map)
    nonsmooth figures OUTDIR                regenerate the paper's figures
    nonsmooth demo [--out DIR]              the paper's three systems, figures and backend table

Errors are reported as one line on stderr (``nonsmooth: error: ...``) with exit
status 1 (2 for command-line usage errors); ``--debug`` shows the traceback.
A progress line is drawn on stderr during long runs when stderr is a terminal.

Everything a command needs is checked before it starts working: matplotlib for
``--plot`` (with the install hint), every output path (its suffix, its directory
writable or creatable, and an existing file refused unless ``--force``), the
types of ``--param`` values against the problem's defaults.
"""

from __future__ import annotations

import argparse
import ast
import functools
import inspect
import os
import re
import sys
import textwrap
import threading
import time
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import NonsmoothError, ProblemError
from .results import write_result

PROG = "nonsmooth"

#: Default tolerances of the command line for the methods whose library API requires them.
CLI_DEFAULTS = {"rtol": 1e-8, "atol": 1e-10, "eps": 1e-3}
#: ``--scale``'s help (simulate and batch): simulate(scale=), the magnitude of y and λ the step's tolerances use.
_SCALE_HELP = ("timestepping: the magnitude of the law's outputs y and multipliers λ in the model's units, which "
               "the step's tolerances are relative to (default 1; set it for models whose y and λ are far from 1)")
#: Default number of time steps over the problem's span when ``--h`` is not given and the
#: problem recommends no step of its own (``Problem.settings``).
DEFAULT_STEPS = 10_000
#: How to install the plotting extra.
PLOT_INSTALL = "pip install 'nonsmooth[plot]'"
#: Suffixes of the files ``--out`` writes, per command.
OUT_SUFFIXES = {"simulate": (".npz", ".csv"), "compare": (".md", ".csv"), "sweep": (".csv",),
                "batch": (".npz", ".csv")}


# --------------------------------------------------------------------------- progress


class Progress:
    """A one-line progress indicator on stderr, drawn only when stderr is a terminal.

    ``update(text)`` changes the text; a background thread redraws it with the
    elapsed time every ``interval`` seconds once the run has lasted ``delay`` seconds,
    and erases it at the end.
    """

    def __init__(self, label: str, stream=None, enabled: bool | None = None, *, delay: float = 1.0,
                 interval: float = 0.5) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.delay, self.interval = delay, interval
        self.enabled = (hasattr(self.stream, "isatty") and self.stream.isatty()) if enabled is None else enabled
        self.text = label
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._start = time.perf_counter()
        self._drawn = False
        self._lock = threading.Lock()

    def update(self, text: str) -> None:
        self.text = text

    def log(self, *args) -> None:
        """Print to stdout, erasing the progress line first so that the two never share a line."""
        with self._lock:
            self._erase()
            sys.stdout.write(" ".join(str(a) for a in args) + "\n")
            sys.stdout.flush()

    def _erase(self) -> None:
        if self._drawn:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self._drawn = False

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            elapsed = time.perf_counter() - self._start
            if elapsed >= self.delay:
                with self._lock:
                    self.stream.write(f"\r\033[K{self.text}  [{elapsed:.0f} s]")
                    self.stream.flush()
                    self._drawn = True

    def __enter__(self) -> "Progress":
        if self.enabled:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._erase()


# --------------------------------------------------------------------------- helpers


def parse_params(items: Sequence[str] | None, defaults: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``["A=2", "x0=[0, 1, 0]"]`` -> ``{"A": 2, "x0": [0, 1, 0]}`` (Python literals, else strings).

    With ``defaults`` (a problem's parameters and their defaults,
    :func:`~nonsmooth.registry.problem_parameters`), each value must have its
    default's type: a number for a float (an int is taken as a float; ``True`` is
    not a number), an integer for an int, ``True``/``False`` for a bool, a sequence of
    numbers for a sequence; a parameter whose default is ``None`` takes any literal.
    Names the defaults do not know are left for the problem to refuse.

    >>> parse_params(["A=2.5", "x0=(0, 1, 0)", "kind=fast"])
    {'A': 2.5, 'x0': (0, 1, 0), 'kind': 'fast'}
    >>> parse_params(["A=2"], {"A": 1.5})
    {'A': 2.0}
    """
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise ProblemError(f"--param expects NAME=VALUE (e.g. --param A=2.0), got {item!r}")
        raw = value.strip()
        try:
            out[key] = ast.literal_eval(raw)
        except (ValueError, SyntaxError):
            out[key] = raw
        if defaults is not None and key in defaults:
            out[key] = _typed(key, out[key], raw, defaults[key])
    return out


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _typed(key: str, value: Any, raw: str, default: Any) -> Any:
    """``value`` checked against the type of the parameter's ``default`` (see :func:`parse_params`)."""
    if default is None:
        return value
    given = f"-p {key}={raw}"
    if isinstance(default, (bool, np.bool_)):
        if isinstance(value, bool):
            return value
        raise ProblemError(f"{given}: {key} is True or False (default {default}), got {raw!r}")
    if isinstance(default, (int, np.integer)):
        if _is_number(value) and float(value).is_integer():
            return int(value)
        raise ProblemError(f"{given}: {key} is an integer (default {default}), got {raw!r}")
    if isinstance(default, (float, np.floating)):
        if isinstance(value, str):
            try:
                value = float(value)  # inf, nan
            except ValueError:
                pass
        if _is_number(value):
            return float(value)
        raise ProblemError(f"{given}: {key} is a number (default {default:g}), got {raw!r}")
    if isinstance(default, str):
        return raw if not isinstance(value, str) else value
    if isinstance(default, (tuple, list, np.ndarray)):
        if isinstance(value, (tuple, list)) and all(_is_number(v) for v in value):
            return value
        raise ProblemError(f"{given}: {key} is a sequence of numbers (default {_format_value(default)}), got {raw!r}")
    return value


def _format_value(v: Any) -> str:
    if isinstance(v, np.ndarray):
        return np.array2string(v, precision=6, separator=", ")
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (tuple, list)) and all(isinstance(e, (int, float)) for e in v):
        return "(" + ", ".join(f"{e:g}" for e in v) + ")"
    if v is None:
        return "(problem default)"
    return repr(v)


def _first_line(doc: str | None) -> str:
    """The first line of a docstring, without reStructuredText markup (``x``, :func:`f`)."""
    text = (doc or "").strip().splitlines()
    line = text[0].strip() if text else ""
    line = re.sub(r":\w+:`~?([^`]*)`", r"\1", line)
    return line.replace("``", "")


def _unwrapped(fn):
    """The Python function behind ``fn``: through functools.partial and numba dispatchers (``py_func``)."""
    for _ in range(8):
        if isinstance(fn, functools.partial):
            fn = fn.func
        elif getattr(fn, "py_func", None) is not None:
            fn = fn.py_func
        else:
            break
    return fn


def describe_callable(fn, name: str | None = None) -> str:
    """``name(signature)  first line of its docstring``: a function as a reader wants to see it.

    Partials show their remaining parameters, numba functions their Python function's
    signature and docstring, lambdas ``(lambda)``; never ``<function ... at 0x...>``.

    >>> def energy(x, k=1.0):
    ...     '''Energy ``k x²/2`` of the spring.'''
    >>> describe_callable(energy)
    'energy(x, k=1.0)  Energy k x²/2 of the spring.'
    >>> describe_callable(functools.partial(energy, k=2.0), "e")
    'e(x)  Energy k x²/2 of the spring.'
    """
    base = _unwrapped(fn)
    own = getattr(base, "__name__", None) or type(base).__name__
    label = name or ("(lambda)" if own == "<lambda>" else own)
    try:
        sig = inspect.signature(fn if isinstance(fn, functools.partial) else base)
        bound = set(fn.keywords) if isinstance(fn, functools.partial) else set()
        params = [q.replace(annotation=q.empty) for q in sig.parameters.values() if q.name not in bound]
        sig = str(sig.replace(parameters=params, return_annotation=sig.empty))
    except (TypeError, ValueError):
        sig = "(...)"
    doc = _first_line(getattr(base, "__doc__", None)) if base is not fn or callable(fn) else ""
    if isinstance(base, type) or doc.startswith(("partial(", own + "(")):
        doc = ""  # a class's or a builtin's generic docstring says nothing about this value
    return f"{label}{sig}  {doc}".rstrip()


def _format_fact(v: Any) -> str:
    """A fact's value on one line where it fits: numbers with ``g``, arrays rounded, text without quotes."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, str):
        return v
    if isinstance(v, np.ndarray) and v.dtype.kind in "biuf":
        return _format_array(v)
    if isinstance(v, (tuple, list)):
        inner = ", ".join(_format_fact(e) for e in v)
        return f"({inner})" if isinstance(v, tuple) else f"[{inner}]"
    return repr(v)


def _format_array(v: np.ndarray) -> str:
    v = np.asarray(v, dtype=float) if v.dtype.kind != "b" else v
    if v.ndim <= 1:
        return "[" + ", ".join(_format_fact(float(e)) if v.dtype.kind != "b" else str(bool(e)) for e in v.ravel()) + "]"
    return "[" + ", ".join(_format_array(row) for row in v) + "]"


def _fact_lines(key: str, v: Any) -> list[str]:
    """The lines ``show`` prints for one fact (a dict gets one line per entry)."""
    if callable(v):
        text = describe_callable(v, key)
        head, sep, doc = text.partition(")  ")
        return [text] if len(text) <= 100 or not sep else [head + ")", "    " + doc]
    if isinstance(v, dict):
        return [f"{key}:"] + [f"    {k}: {_format_fact(e)}" for k, e in v.items()]
    if isinstance(v, np.ndarray) and v.ndim == 2:
        return [f"{key} =", *(f"    {_format_array(row)}" for row in v)]
    return [f"{key} = {_format_fact(v)}"]


def _bound_text(bound) -> str:
    if callable(bound):
        base = _unwrapped(bound)
        name = getattr(base, "__name__", "") or "(function)"
        return "(lambda)" if name == "<lambda>" else name
    return _format_fact(bound)


def describe_law(law, args=None, t: float = 0.0, m: int | None = None) -> list[str]:
    """Lines describing a law: its kind and bounds, callables by name and docstring, values at ``t`` if they vary.

    >>> from nonsmooth.laws import Relay, Sign
    >>> describe_law(Sign())
    ['Relay(lb = -1, ub = 1): Sign']
    """
    from .laws import Complementarity, Relay, Stack, Stiction

    if isinstance(law, Stack):
        lines = [f"Stack of {len(law.laws)} laws, one per component:"]
        for i, part in enumerate(law.laws):
            sub = describe_law(part, args, t)
            lines += [f"  [{i + 1}] {sub[0]}", *("      " + s for s in sub[1:])]
        return lines
    if isinstance(law, Relay):
        head = f"Relay(lb = {_bound_text(law.lb)}, ub = {_bound_text(law.ub)})"
        if not law.is_time_dependent and np.all(np.asarray(law.lb) == -1.0) and np.all(np.asarray(law.ub) == 1.0):
            head += ": Sign"
        lines = [head]
        for name, bound in (("lb", law.lb), ("ub", law.ub)):
            if callable(bound):
                lines.append(f"  {name}: {describe_callable(bound)}")
        if law.is_time_dependent:
            try:
                arr = law.arrays(m or law.size or 1, t, args)
                lb, ub = (_format_fact(float(b[0]) if b.size == 1 else b) for b in (arr.lb, arr.ub))
                lines.append(f"  at t = {t:g}: lb = {lb}, ub = {ub}")
            except Exception as exc:  # a bound that cannot be evaluated here: say so, keep showing
                lines.append(f"  (bounds at t = {t:g} cannot be evaluated: {exc})")
        return lines
    if isinstance(law, Stiction):
        return [f"Stiction(dynamic = {_format_fact(law.dynamic)}, static = {_format_fact(law.static)})"]
    if isinstance(law, Complementarity):
        return ["Complementarity(): 0 ≤ y ⊥ λ ≥ 0"]
    return [repr(law)]


def _table(rows: list[list[str]], header: list[str]) -> str:
    rows = [header, *rows]
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = []
    for j, r in enumerate(rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _use_agg() -> None:
    """Render to files only: no window system is needed (or used)."""
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps", "cairo"):
        matplotlib.use("Agg")


def require_matplotlib(what: str) -> None:
    """Raise, with the install hint, unless matplotlib can be imported (``what`` needs it)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ProblemError(f"{what} needs matplotlib, which is not installed; "
                           f"install it with: {PLOT_INSTALL}") from None


def plot_suffixes() -> tuple[str, ...]:
    """The file suffixes matplotlib can write (``.png``, ``.pdf``, ``.svg``, ...)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return tuple(sorted("." + k for k in FigureCanvasBase.get_supported_filetypes()))


def check_directory(flag: str, directory: str) -> None:
    """Raise unless ``directory`` is a writable directory or can be created (its nearest existing ancestor is one)."""
    directory = os.path.abspath(directory or ".")
    existing = directory
    while not os.path.exists(existing):
        parent = os.path.dirname(existing)
        if parent == existing:
            break
        existing = parent
    if not os.path.isdir(existing):
        raise ProblemError(f"{flag}: cannot create the directory {directory}: {existing} is a file, not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        what = "write into" if existing == directory else "create the directory"
        raise ProblemError(f"{flag}: cannot {what} {directory}: {existing} is not writable")


def check_output(flag: str, path: str, *, force: bool, suffixes: Sequence[str] = ()) -> str:
    """Check an output file before any work: its suffix, its directory, and no existing file unless ``force``.

    Returns the path. Raises ProblemError naming the flag and what to do.
    """
    path = os.fspath(path)
    if suffixes and not path.lower().endswith(tuple(suffixes)):
        if len(suffixes) > 4:  # matplotlib's many formats
            raise ProblemError(f"{flag} must end in a suffix matplotlib writes ({', '.join(suffixes)}), got {path!r}")
        raise ProblemError(f"{flag} must end in {' or '.join(suffixes)}, got {path!r}")
    if os.path.isdir(path):
        raise ProblemError(f"{flag} {path!r} is a directory; give a file name")
    if os.path.exists(path):
        if not force:
            raise ProblemError(f"{flag} {path!r} exists; pass --force to overwrite it")
        if not os.access(path, os.W_OK):
            raise ProblemError(f"{flag}: cannot overwrite {path!r}: it is not writable")
    check_directory(flag, os.path.dirname(os.path.abspath(path)))
    return path


def _check_outputs(args, command: str) -> None:
    """The checks of ``--out`` and ``--plot`` of ``command``, before it does anything."""
    out, plot_path, force = getattr(args, "out", None), getattr(args, "plot", None), getattr(args, "force", False)
    if plot_path:
        require_matplotlib("--plot")
        check_output("--plot", plot_path, force=force, suffixes=plot_suffixes())
    if out:
        check_output("--out", out, force=force, suffixes=OUT_SUFFIXES[command])
    if out and plot_path and os.path.abspath(out) == os.path.abspath(plot_path):
        raise ProblemError("--out and --plot name the same file")


# --------------------------------------------------------------------------- commands


def cmd_list(args) -> int:
    from .registry import get_problem, list_problems

    rows = []
    for name in list_problems():
        try:
            desc = get_problem(name).description
        except Exception as exc:  # a plugin or a module that fails to build: say so, keep listing
            desc = f"(cannot be built: {type(exc).__name__}: {exc})"
        rows.append([name, desc])
    print(_table(rows, ["problem", "description"]))
    return 0


def cmd_show(args) -> int:
    from .registry import get_problem, problem_parameters

    defaults = problem_parameters(args.name)
    p = get_problem(args.name)
    n = p.x0.size
    print(f"{p.name}: {p.description}")
    print()
    if p.equations:
        print("equations:")
        for line in p.equations.strip("\n").splitlines():
            print("    " + line)
        print()
    print("parameters (--param NAME=VALUE):")
    rows = [[k, _format_value(v), _format_value(p.params.get(k)) if k in p.params else ""] for k, v in defaults.items()]
    print(_table(rows, ["name", "default", "value used"]))
    print()
    t0 = float(p.t_span[0])
    print(f"x0        {_format_fact(p.x0)}  (n = {n})")
    print(f"t_span    {_format_value(tuple(p.t_span))}")
    settings = getattr(p, "settings", None)
    if settings:
        print("settings  " + ", ".join(f"{k} = {_format_fact(v)}" for k, v in settings.items())
              + "  (used by simulate when not given)")
    try:
        dims = p.system.dimensions(p.x0)
        shape = f" (n = {dims[0]}, m = {dims[1]})"
    except Exception:  # a system without dimensions(): its name suffices
        shape = ""
    print(f"system    {type(p.system).__name__}{shape}")
    law = getattr(p.system, "law", None)
    if law is not None:
        m = dims[1] if shape else None
        lines = describe_law(law, getattr(p.system, "args", None), t0, m)
        print(f"law       {lines[0]}")
        for line in lines[1:]:
            print("          " + line)
    expect = getattr(p, "expect", None)
    if callable(expect):
        doc = _first_line(getattr(_unwrapped(expect), "__doc__", None))
        if doc:
            print(f"checks    {doc}")
    if p.facts:
        print()
        print("facts:")
        for k, v in p.facts.items():
            for line in _fact_lines(k, v):
                print("    " + line)
    print()
    print(textwrap.fill(f"reference: {p.reference}", 100, subsequent_indent="    ", break_on_hyphens=False,
                        break_long_words=False))
    return 0


def _step_defaults(args, p, t_span) -> tuple[dict[str, Any], str]:
    """``h`` and ``theta`` for time-stepping: given > the problem's ``settings`` > span / DEFAULT_STEPS and 1.

    Returns the values and a note saying where the defaults came from ("" when all were given).
    """
    settings = dict(getattr(p, "settings", None) or {})
    out, from_problem, notes = {}, [], []
    if getattr(args, "h", None) is not None:
        out["h"] = args.h
    elif "h" in settings:
        out["h"] = float(settings["h"])
        from_problem.append("h")
    else:
        out["h"] = (t_span[1] - t_span[0]) / DEFAULT_STEPS
        notes.append(f"h = span / {DEFAULT_STEPS}")
    if getattr(args, "theta", None) is not None:
        out["theta"] = args.theta
    elif "theta" in settings:
        out["theta"] = float(settings["theta"])
        from_problem.append("theta")
    else:
        out["theta"] = 1.0
    if from_problem:
        notes.insert(0, f"{', '.join(from_problem)} from the problem's settings")
    return out, "; ".join(notes)


def _method_options(args, t_span, p=None) -> tuple[dict[str, Any], str]:
    """Options of ``simulate`` from the command line and a note on the defaults used.

    An option that does not apply to the method is an error.
    """
    given = {k: getattr(args, k) for k in ("h", "theta", "backend", "rtol", "atol", "eps", "save_every", "scale")
             if getattr(args, k, None) is not None}
    applies = {"timestepping": {"h", "theta", "backend", "save_every", "scale"}, "event": {"rtol", "atol"},
               "regularized": {"eps", "rtol", "atol"}}[args.method]
    wrong = sorted(set(given) - applies)
    if wrong:
        flags = ", ".join("--" + w.replace("_", "-") for w in wrong)
        raise ProblemError(f"{flags} do(es) not apply to --method {args.method} (it takes "
                           f"{', '.join('--' + a for a in sorted(applies))})")
    opts: dict[str, Any] = {}
    note = ""
    if args.method == "timestepping":
        opts, note = _step_defaults(args, p, t_span)
        opts["backend"] = given.get("backend", "auto")
        for k in ("save_every", "scale"):
            if k in given:
                opts[k] = given[k]
    else:
        for k in sorted(applies):
            opts[k] = given.get(k, CLI_DEFAULTS[k])
        missing = sorted(applies - set(given))
        if missing:
            note = ", ".join(f"{k} = {CLI_DEFAULTS[k]:g}" for k in missing) + " (the command line's defaults)"
    return opts, note


def _problem_and_span(args):
    from .registry import get_problem, problem_parameters

    params = parse_params(args.param, problem_parameters(args.name))
    p = get_problem(args.name, **params)
    return p, _span(args, p)


def _span(args, p) -> tuple[float, float]:
    """The problem's ``t_span``, its end replaced by ``--t-end`` when given (and checked)."""
    t0, t1 = (float(v) for v in p.t_span)
    if args.t_end is not None:
        t1 = float(args.t_end)
        if not t1 > t0:
            raise ProblemError(f"--t-end must exceed the start time {t0:g}, got {t1:g}")
    return t0, t1


def cmd_simulate(args) -> int:
    from .methods import simulate

    _check_outputs(args, "simulate")  # before the run, not after it
    p, t_span = _problem_and_span(args)
    opts, note = _method_options(args, t_span, p)
    print(f"{p.name}: {p.description}")
    print("options     " + ", ".join(f"{k} = {_format_value(v)}" for k, v in opts.items())
          + f", t_span = {_format_value(t_span)}")
    if note:
        print(f"defaults    {note}")
    with Progress(f"simulating {p.name} ({args.method})"):
        res = simulate(p, None, t_span, method=args.method, **opts)
    print(res.summary())
    if args.out:
        print(f"wrote       {write_result(res, args.out)}")
    if args.plot:
        _use_agg()
        from . import plot

        print(f"wrote       {plot.save(plot.overview(res, p), args.plot)}")
    return 0 if res.success else 1


def cmd_backends(args) -> int:
    from .backends import describe

    rows = []
    for r in describe():
        rows.append([r["name"], "yes" if r["installed"] else "no", r["accepts"] or "—",
                     r["summary"] if r["installed"] else (r["install"] or r["summary"])])
    print(_table(rows, ["backend", "installed", "accepts", "summary (or how to install)"]))
    print()
    print("'auto' picks one of these per problem; pass --backend NAME to simulate or compare to choose.")
    return 0


def _progress_callback(progress: Progress, label: str):
    def update(i: int, n: int, name: str) -> None:
        progress.update(f"{label}: [{i + 1}/{n}] {name}")

    return update


def run_compare(name: str, *, h: float, t_end: float | None = None, params: dict | None = None,
                backends: Sequence[str] | None = None, theta: float = 1.0, reference: bool = True):
    from .compare import compare_backends

    with Progress(f"comparing backends on {name}") as progress:
        return compare_backends(name, h=h, t_end=t_end, params=params, backends=backends, theta=theta,
                                reference=reference, progress=_progress_callback(progress, f"comparing on {name}"))


def cmd_compare(args) -> int:
    from .registry import problem_parameters

    _check_outputs(args, "compare")
    p, t_span = _problem_and_span(args)
    step, _ = _step_defaults(args, p, t_span)
    cmp = run_compare(args.name, h=step["h"], t_end=t_span[1],
                      params=parse_params(args.param, problem_parameters(args.name)),
                      backends=args.backends.split(",") if args.backends else None, theta=step["theta"],
                      reference=not args.no_reference)
    print(cmp.table())
    if args.out:
        path = os.fspath(args.out)
        if os.path.dirname(path):
            os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(cmp.to_csv() if path.endswith(".csv") else cmp.to_markdown())
        print(f"\nwrote {path}")
    if args.plot:
        _use_agg()
        from . import plot

        print(f"wrote {plot.save(plot.backend_comparison(cmp), args.plot)}")
    return 0 if any(r.ok for r in cmp.runs) else 1


def cmd_figures(args) -> int:
    require_matplotlib("nonsmooth figures")
    check_directory("figures OUTDIR", args.outdir)
    _use_agg()
    from . import figures

    names = args.only.split(",") if args.only else None
    with Progress("drawing figures") as progress:
        written = figures.paper_figures(args.outdir, names=names, quick=args.quick,
                                        progress=lambda text: progress.update(f"drawing figures: {text}"),
                                        log=progress.log)
    print(f"\n{len(written)} figures in {os.path.abspath(args.outdir)}")
    return 0


def cmd_demo(args) -> int:
    require_matplotlib("nonsmooth demo")
    check_directory("--out", args.out)
    _use_agg()
    from . import figures

    with Progress("demo") as progress:
        written = figures.demo(args.out, quick=args.quick, progress=lambda text: progress.update(f"demo: {text}"),
                               log=progress.log)
    print()
    print(f"The demo wrote {len(written)} files under {os.path.abspath(args.out)}:")
    for path in written:
        print(f"  {path}")
    return 0


def parse_grid(items: Sequence[str] | None, flag: str = "--grid") -> dict[str, np.ndarray]:
    """``["gamma1=0.1:1.5:15", "M=1,5,10"]`` -> parameter -> values (``start:stop:num`` is a linspace).

    >>> {k: v.tolist() for k, v in parse_grid(["g=0:1:3", "M=1,5"]).items()}
    {'g': [0.0, 0.5, 1.0], 'M': [1.0, 5.0]}
    """
    out: dict[str, np.ndarray] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier() or not value.strip():
            raise ProblemError(f"{flag} expects NAME=START:STOP:NUM or NAME=V1,V2,..., got {item!r}")
        try:
            if ":" in value:
                start, stop, num = value.split(":")
                n = int(num)
                if n < 1:
                    raise ValueError
                out[key] = np.linspace(float(start), float(stop), n)
            else:
                out[key] = np.array([float(v) for v in value.split(",")])
        except ValueError:
            raise ProblemError(f"{flag} {key}: expected START:STOP:NUM (NUM >= 1) or comma-separated numbers, "
                               f"got {value!r}") from None
    if not out:
        raise ProblemError(f"at least one {flag} NAME=... is needed")
    return out


def cmd_batch(args) -> int:
    from .methods.batch import simulate_batch
    from .registry import get_problem

    params = parse_grid(args.param, flag="--param")
    _check_outputs(args, "batch")
    p = get_problem(args.name)
    t0, t1 = _span(args, p)
    step, note = _step_defaults(args, p, (t0, t1))
    sizes = {k: v.size for k, v in params.items()}
    print(f"{p.name}: a batch of {max(sizes.values())} members ({', '.join(params)} varied), h = {step['h']:g}, "
          f"theta = {step['theta']:g}, t_span = {_format_value((t0, t1))}" + (f" ({note})" if note else ""))
    with Progress(f"batch of {p.name}"):
        res = simulate_batch(args.name, t_span=(t0, t1), params=params, h=step["h"], theta=step["theta"],
                             summary_from=args.summary_from, workers=args.workers,
                             **({} if args.scale is None else {"scale": args.scale}))
    print(res.summary())
    if args.out:
        print(f"wrote {res.save(args.out)}")
    return 0 if res.success.all() else 1


def cmd_sweep(args) -> int:
    from .registry import get_problem
    from .sweep import sweep

    grid = parse_grid(args.grid)
    p = get_problem(args.name)
    outcome = args.outcome or ("classify" if p.facts.get("classify") else "final_state")
    if outcome == "classify" and not p.facts.get("classify"):
        raise ProblemError(f"problem {p.name!r} has no classifier; use --outcome final_state")
    swept = [k for k, v in grid.items() if v.size > 1]
    if args.plot and (len(swept) != 2 or outcome != "classify"):  # before the runs, not after them
        raise ProblemError("--plot draws a classifier's region map over two swept parameters; this sweep has "
                           f"{len(swept)} swept ({', '.join(swept) or 'none'}) and outcome {outcome}")
    _check_outputs(args, "sweep")
    if args.store and os.path.exists(args.store) and not os.path.isdir(args.store):
        raise ProblemError(f"--store {args.store!r} is a file; give a directory (a zarr store)")
    t0, t1 = _span(args, p)
    step, _ = _step_defaults(args, p, (t0, t1))
    opts = {"h": step["h"], "theta": step["theta"], "t_span": (t0, t1)}
    if args.summary_from is not None:
        opts["summary_from"] = args.summary_from
    points = int(np.prod([v.size for v in grid.values()]))
    print(f"{p.name}: sweeping {' × '.join(f'{k} ({v.size})' for k, v in grid.items())} = {points} points, "
          f"outcome {outcome}, h = {step['h']:g}, theta = {step['theta']:g}, t_span = {_format_value((t0, t1))}"
          + (f", store {args.store}" if args.store else "") + (f", scheduler {args.scheduler}" if args.scheduler
                                                                 else ""))
    res = sweep(args.name, grid, simulate_options=opts, outcome=outcome, store=args.store,
                chunk_size=args.chunk_size, client=args.scheduler)
    names = list(res.names)
    cells = res.categories() if res.labels is not None else None
    rows = []
    for idx in np.ndindex(res.shape):
        point = [f"{res.values[a][i]:g}" for a, i in enumerate(idx)]
        value = cells[idx] if cells is not None else " ".join(f"{v:.6g}" for v in np.atleast_1d(res.outcomes[idx]))
        rows.append([*point, value, res.failures.get(idx, "")])
    if len(rows) <= 50:
        print(_table([r[:-1] + ([f"failed: {r[-1]}"] if r[-1] else []) for r in rows], [*names, "outcome"]))
    print(res.summary())
    if args.out:
        path = os.fspath(args.out)
        if os.path.dirname(path):
            os.makedirs(os.path.dirname(path), exist_ok=True)
        import csv

        with open(path, "w", encoding="utf-8", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow([*names, "outcome", "failure"])
            writer.writerows(rows)
        print(f"wrote {path}")
    if args.plot:
        _use_agg()
        from . import plot

        axes = [names.index(k) for k in swept]
        cats = np.moveaxis(res.categories(), axes, [0, 1]).reshape(res.shape[axes[0]], res.shape[axes[1]], -1)[..., 0]
        fig = plot.region_map(cats.T, res.values[axes[0]], res.values[axes[1]], xlabel=swept[0], ylabel=swept[1],
                              title=f"{p.name}: {outcome}", order=[*res.labels, "chunk failed"])
        print(f"wrote {plot.save(fig, args.plot)}")
    return 0 if not res.failures else 1


# --------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Simulate differential inclusions (relays, dry friction, complementarity) by implicit "
                    "time-stepping, with an event-driven reference and the problems of Kiseleva, Kuznetsov "
                    "and Leonov (2018).",
        epilog="Run 'nonsmooth COMMAND --help' for the options of a command.",
    )
    parser.add_argument("--debug", action="store_true", help="show the full traceback on errors")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("list", help="list the registered problems", description="List the registered problems.")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("show", help="equations, parameters and reference of a problem",
                       description="Show a problem's equations, its parameters with their defaults, and its reference.")
    p.add_argument("name", help="problem name (see 'nonsmooth list')")
    p.set_defaults(func=cmd_show)

    def problem_args(p):
        p.add_argument("name", help="problem name (see 'nonsmooth list')")
        p.add_argument("--param", "-p", action="append", metavar="NAME=VALUE",
                       help="override a problem parameter (Python literal), repeatable: -p A=2.0 -p 'x0=[0,1,0]'")
        p.add_argument("--t-end", type=float, help="end time (default: the problem's)")

    p = sub.add_parser("simulate", help="simulate a problem and print a summary",
                       description="Simulate a registered problem and print a summary (steps, backend, max "
                                   "residual, wall time, final state).")
    problem_args(p)
    p.add_argument("--method", choices=("timestepping", "event", "regularized"), default="timestepping",
                   help="solution method (default: timestepping)")
    p.add_argument("--backend", help="one-step backend for timestepping (default: auto; see 'nonsmooth backends')")
    p.add_argument("--h", type=float, help=f"time step for timestepping (default: the problem's, else span / "
                                           f"{DEFAULT_STEPS})")
    p.add_argument("--theta", type=float, help="θ of the θ-method, in (0, 1] (default: the problem's, else 1, "
                                               "implicit Euler)")
    p.add_argument("--rtol", type=float,
                   help=f"relative tolerance, event/regularized (default {CLI_DEFAULTS['rtol']:g})")
    p.add_argument("--atol", type=float,
                   help=f"absolute tolerance, event/regularized (default {CLI_DEFAULTS['atol']:g})")
    p.add_argument("--eps", type=float,
                   help=f"regularization ε for --method regularized (default {CLI_DEFAULTS['eps']:g})")
    p.add_argument("--save-every", type=int, metavar="K",
                   help="timestepping: keep every K-th step (the last always), for long runs (default 1)")
    p.add_argument("--scale", type=float, help=_SCALE_HELP)
    p.add_argument("--out", metavar="FILE", help="write the trajectory to FILE.npz or FILE.csv")
    p.add_argument("--plot", metavar="FILE", help="write an overview figure (FILE.png, .pdf, .svg; needs matplotlib)")
    force_arg(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("backends", help="list the one-step backends and what they accept",
                       description="List every registered one-step backend: installed or not, what problems it "
                                   "accepts, and a summary (or how to install it).")
    p.set_defaults(func=cmd_backends)

    p = sub.add_parser("compare", help="run a problem with every backend and print a table",
                       description="Run the time-stepping of a problem once per one-step backend and print time "
                                   "per step, iterations, max residual, deviation from the best run and error "
                                   "against the event-driven reference.")
    problem_args(p)
    p.add_argument("--h", type=float, help=f"time step (default: the problem's, else span / {DEFAULT_STEPS})")
    p.add_argument("--theta", type=float, help="θ of the θ-method (default: the problem's, else 1)")
    p.add_argument("--backends", metavar="A,B,...", help="comma-separated backends (default: all registered)")
    p.add_argument("--no-reference", action="store_true", help="skip the event-driven reference run")
    p.add_argument("--out", metavar="FILE", help="write the table to FILE.md or FILE.csv")
    p.add_argument("--plot", metavar="FILE", help="write bar charts of the solve time per step (FILE.png; needs "
                                                  "matplotlib)")
    force_arg(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("sweep", help="run a problem over a grid of parameters, in batches",
                       description="Run the compiled time-stepping of a problem over the Cartesian product of "
                                   "parameter values in chunked batches and print the outcomes (the problem's "
                                   "classifier when it has one, else the final states); --store keeps the sweep "
                                   "in a zarr directory and resumes it, --scheduler runs the chunks on a Dask "
                                   "cluster, --plot draws the region map of two swept parameters.")
    p.add_argument("name", help="problem name (see 'nonsmooth list')")
    p.add_argument("--grid", "-g", action="append", metavar="NAME=SPEC", required=True,
                   help="a swept parameter, repeatable: NAME=START:STOP:NUM (linspace) or NAME=V1,V2,... "
                        "(a single value fixes a parameter)")
    p.add_argument("--t-end", type=float, help="end time (default: the problem's)")
    p.add_argument("--h", type=float, help=f"time step (default: the problem's, else span / {DEFAULT_STEPS})")
    p.add_argument("--theta", type=float, help="θ of the θ-method (default: the problem's, else 1)")
    p.add_argument("--summary-from", type=float, help="classify over t >= this time (default: the last tenth of "
                                                      "the run)")
    p.add_argument("--outcome", choices=("classify", "final_state"),
                   help="what to record per point: classify (the problem's classifier; the default when it has "
                        "one) or final_state")
    p.add_argument("--store", metavar="DIR.zarr", help="keep the sweep in this zarr directory, chunk by chunk; "
                                                       "run again with the same arguments to resume it")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the chunks on this Dask scheduler "
                                                          "(e.g. tcp://10.0.0.5:8786)")
    p.add_argument("--chunk-size", type=int, help="points per batch (default: 2048, or the store's)")
    p.add_argument("--out", metavar="FILE.csv", help="write the outcomes as CSV (one row per point)")
    p.add_argument("--plot", metavar="FILE.png", help="region map (two swept parameters; needs matplotlib)")
    force_arg(p)
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("batch", help="simulate many members of a problem at once (compiled, every core)",
                       description="Simulate N members of a registered problem in one compiled batch: each --param "
                                   "gives N values (members are zipped, not a grid); print the members' summary.")
    p.add_argument("name", help="problem name (see 'nonsmooth list')")
    p.add_argument("--param", "-p", action="append", metavar="NAME=SPEC", required=True,
                   help="a varied parameter, repeatable: NAME=START:STOP:NUM (linspace) or NAME=V1,V2,...; "
                        "every --param has the same number of values")
    p.add_argument("--t-end", type=float, help="end time (default: the problem's)")
    p.add_argument("--h", type=float, help=f"time step (default: the problem's, else span / {DEFAULT_STEPS})")
    p.add_argument("--theta", type=float, help="θ of the θ-method (default: the problem's, else 1)")
    p.add_argument("--summary-from", type=float, help="summaries over t >= this time (default: the whole run)")
    p.add_argument("--workers", type=int, help="threads (default: every core)")
    p.add_argument("--scale", type=float, help=_SCALE_HELP)
    p.add_argument("--out", metavar="FILE", help="write the members (.npz: every array; .csv: a row per member)")
    force_arg(p)
    p.set_defaults(func=cmd_batch)

    p = sub.add_parser("figures", help="regenerate the paper's figures",
                       description="Regenerate the figures of Kiseleva, Kuznetsov and Leonov (2018) and one "
                                   "overview figure per registered problem into OUTDIR.")
    p.add_argument("outdir", help="directory to write PNG files into (created if missing; the figures' files in it "
                                  "are regenerated)")
    p.add_argument("--only", metavar="A,B,...", help="comma-separated figure names (default: all): "
                   + ", ".join(_figure_names()))
    p.add_argument("--quick", action="store_true", help="coarser steps and shorter horizons (for tests)")
    p.set_defaults(func=cmd_figures)

    p = sub.add_parser("demo", help="the paper's three systems: figures and the backend table",
                       description="Simulate the Watt governor, the drill and the Chua system with the default "
                                   "backend, write their figures and the backend comparison table into DIR, "
                                   "and print where they are.")
    p.add_argument("--out", default="out", metavar="DIR", help="output directory (default: out; the demo's files "
                                                               "in it are regenerated)")
    p.add_argument("--quick", action="store_true", help="coarser steps and shorter horizons (for tests)")
    p.set_defaults(func=cmd_demo)
    return parser


def force_arg(p) -> None:
    p.add_argument("--force", action="store_true", help="overwrite existing --out/--plot files (refused otherwise)")


def _figure_names() -> list[str]:
    try:
        from .figures import figure_names

        return figure_names()
    except Exception:  # a broken plugin must not break --help
        return ["(see nonsmooth.figures.figure_names())"]


def _version() -> str:
    from . import __version__

    return __version__


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 success, 1 error, 2 usage error)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors (argparse printed them)
        return int(exc.code or 0)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. 'nonsmooth list | head'
        return 0
    except Exception as exc:
        if args.debug:
            raise
        known = isinstance(exc, (NonsmoothError, ValueError, OSError, ImportError))
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        prefix = "error" if known else f"internal error ({type(exc).__name__})"
        hint = "" if known else " [rerun with --debug for the traceback]"
        print(f"{PROG}: {prefix}: {text}{hint}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
