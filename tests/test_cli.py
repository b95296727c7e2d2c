"""The command line: in-process through nonsmooth.cli.main, plus one console-script smoke test."""

import io
import os
import signal
import subprocess
import sys
import time

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import nonsmooth as ns  # noqa: E402
from nonsmooth import cli  # noqa: E402
from nonsmooth.registry import problem_parameters  # noqa: E402

COMMANDS = ["list", "show", "simulate", "backends", "compare", "sweep", "figures", "demo"]


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_list_names_every_problem_with_its_description(capsys):
    code, out, err = run(capsys, "list")
    assert code == 0 and err == ""
    for name in ns.list_problems():
        assert any(line.startswith(name + " ") for line in out.splitlines())
    assert ns.get_problem("drill").description in out


def test_show_prints_equations_parameters_defaults_and_reference(capsys):
    code, out, _ = run(capsys, "show", "drill")
    assert code == 0
    p = ns.get_problem("drill")
    for name, default in problem_parameters("drill").items():
        line = next(line for line in out.splitlines() if line.startswith(name + " "))
        if isinstance(default, float):
            assert f"{default:g}" in line
    assert p.equations.splitlines()[0] in out
    assert " ".join(p.reference.split()) in " ".join(out.split())  # wrapped to the terminal, words intact
    assert "theorem_conditions:" in out  # facts are listed, a dict one entry per line
    assert "gamma0 < a/2: True" in out
    assert "law       Relay(lb = friction_lb, ub = friction_ub)" in out  # numba bounds by name, with their docs
    assert "at t = 0: lb = -0.3, ub = 1.5" in out
    assert "equilibrium(gamma, a, c)" in out  # callables by name and signature


@pytest.mark.parametrize("name", ns.list_problems())
def test_show_prints_no_object_reprs(capsys, name):
    code, out, err = run(capsys, "show", name)
    assert code == 0, err
    for junk in ("<function", " at 0x", "CPUDispatcher", "functools.partial", "array("):
        assert junk not in out, f"{junk!r} in 'nonsmooth show {name}'"
    assert "law       " in out and "facts:" in out


def test_show_rounds_arrays_and_names_lambdas():
    assert cli._format_fact(np.array([[0.0, 1 / 3], [6.588308123, -2.8e-3]])) == "[[0, 0.333333], [6.58831, -0.0028]]"
    assert cli._format_fact(np.float64(0.1) + 0.2) == "0.3"
    assert cli._format_fact(np.True_) == "True"
    assert cli.describe_callable(lambda t: 2 * t) == "(lambda)(t)"
    law = ns.Relay(lambda t: -1.0 - t, 1.0)
    lines = cli.describe_law(law, t=0.5)
    assert lines[0] == "Relay(lb = (lambda), ub = 1)" and lines[-1] == "  at t = 0.5: lb = -1.5, ub = 1"
    assert cli.describe_law(ns.Stack([ns.Sign(), ns.Complementarity()]))[1:] == [
        "  [1] Relay(lb = -1, ub = 1): Sign", "  [2] Complementarity(): 0 ≤ y ⊥ λ ≥ 0"]


def test_simulate_prints_summary_and_writes_npz_csv_png(capsys, tmp_path):
    npz, csv, png = tmp_path / "w.npz", tmp_path / "w.csv", tmp_path / "w.png"
    code, out, err = run(capsys, "simulate", "watt", "--h", "0.01", "--t-end", "5", "-p", "A=2.0",
                         "--out", str(npz), "--plot", str(png))
    assert code == 0, err
    assert "steps       500" in out and "max residual" in out and "final x" in out and "h = 0.01" in out
    data = np.load(npz)
    ref = ns.simulate(ns.get_problem("watt", A=2.0), t_span=(0, 5), h=0.01)
    np.testing.assert_allclose(data["x"], ref.x)
    assert str(data["status"]) == "success"
    assert open(png, "rb").read(4) == b"\x89PNG"
    code, out, _ = run(capsys, "simulate", "watt", "--h", "0.01", "--t-end", "5", "-p", "A=2.0", "--out", str(csv))
    assert code == 0
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    header = open(csv).readline().strip().split(",")
    assert header[:4] == ["t", "y1", "y2", "y3"] and header[4] == "lam[y1]"  # the states by the paper's names
    np.testing.assert_allclose(table[:, 1:4], ref.x)


def test_simulate_event_and_regularized_methods(capsys):
    code, out, err = run(capsys, "simulate", "watt", "--t-end", "3", "--method", "event", "--rtol", "1e-9")
    assert code == 0, err
    assert "method      event" in out and "rtol = 1e-09" in out and "atol = 1e-10" in out
    code, out, err = run(capsys, "simulate", "watt", "--t-end", "3", "--method", "regularized", "--eps", "0.01")
    assert code == 0, err
    assert "method      regularized" in out and "eps = 0.01" in out


def test_simulate_with_named_backend(capsys):
    code, out, err = run(capsys, "simulate", "two_masses", "--t-end", "2", "--h", "0.01", "--backend", "lemke")
    assert code == 0, err
    assert "backend lemke" in out


@pytest.mark.parametrize("argv, match", [
    (["show", "nope"], "unknown problem 'nope'"),
    (["simulate", "watt", "-p", "Q=1"], "has no parameter 'Q'"),
    (["simulate", "watt", "-p", "A"], "--param expects NAME=VALUE"),
    (["simulate", "watt", "--method", "event", "--h", "0.1"], "--h do(es) not apply to --method event"),
    (["simulate", "watt", "--h", "-1"], "h must be"),
    (["simulate", "watt", "--t-end", "-1"], "--t-end must exceed"),
    (["simulate", "watt", "--backend", "nope"], "unknown backend 'nope'"),
    (["simulate", "watt", "--h", "0.1", "--out", "x.txt"], "--out must end in .npz or .csv"),
    (["simulate", "watt", "--plot", "x.txt"], "--plot must end in a suffix matplotlib writes"),
    (["simulate", "watt", "-p", "A=True"], "-p A=True: A is a number (default 1.5), got 'True'"),
    (["simulate", "watt", "-p", "A=fast"], "A is a number"),
    (["simulate", "watt", "-p", "x0=oops"], "x0"),
    (["compare", "watt", "--out", "x.txt"], "--out must end in .md or .csv"),
    (["sweep", "watt", "-g", "A=1.1,2", "--plot", "s.png"], "region map over two swept parameters"),
    (["sweep", "stiction", "-g", "alpha=1.1,2", "--outcome", "classify"], "'stiction' has no classifier"),
    (["sweep", "watt", "-g", "A=1,2", "--chunk-size", "0"], "chunk_size must be a positive integer"),
    (["figures", "/tmp/never", "--only", "nope"], "unknown figure(s) 'nope'"),
])
def test_errors_are_one_line_with_nonzero_status(capsys, argv, match):
    code, out, err = run(capsys, *argv)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("nonsmooth: error: ")
    assert match in lines[0]
    assert "Traceback" not in err


def test_usage_errors_exit_2(capsys):
    code, _, err = run(capsys, "simulate", "watt", "--method", "magic")
    assert code == 2 and "invalid choice: 'magic'" in err
    code, _, err = run(capsys)
    assert code == 2 and "required" in err


def test_debug_shows_the_traceback():
    with pytest.raises(ns.ProblemError, match="unknown problem"):
        cli.main(["--debug", "show", "nope"])


@pytest.mark.parametrize("command", COMMANDS)
def test_help_on_every_command(capsys, command):
    code, out, _ = run(capsys, command, "--help")
    assert code == 0 and out.startswith(f"usage: nonsmooth {command}")


def test_backends_table_lists_installed_and_missing(capsys):
    code, out, _ = run(capsys, "backends")
    assert code == 0
    rows = {line.split()[0]: line for line in out.splitlines()[2:] if line.strip() and not line.startswith("'")}
    for r in ns.backends.describe():
        assert r["name"] in rows
        assert (" yes " in rows[r["name"]]) == bool(r["installed"])


def test_compare_prints_a_row_per_backend(capsys, tmp_path):
    md = tmp_path / "cmp.md"
    code, out, err = run(capsys, "compare", "watt", "--t-end", "2", "--h", "0.01",
                         "--backends", "auto,closed_form,lemke", "--out", str(md))
    assert code == 0, err
    body = out.split("\n\n")[1].splitlines()
    assert body[0].split()[:2] == ["backend", "status"] and "solve µs/step" in body[0]
    names = [line.split()[0] for line in body[2:5]]
    assert names == ["auto", "closed_form", "lemke"]
    assert body[5].startswith("compiled loop (closed_form)")  # the compiled loop, on its own row
    assert all("success" in line for line in body[2:6])
    assert "reference: event-driven" in out and "not comparable with the solve times" in out
    assert open(md).read().count("| success |") == 4


def _noisy_simulate(monkeypatch):
    """Make every run of the backends write to fd 1 past sys.stdout, as a native solver's banner does."""
    import ctypes

    import nonsmooth.methods

    libc = ctypes.CDLL(None)
    real = nonsmooth.methods.simulate

    def noisy(*args, **kwargs):
        os.write(1, b"NATIVE BANNER (write)\n")
        libc.printf(b"NATIVE BANNER (printf)\n")  # C stdio: block-buffered when fd 1 is a file
        return real(*args, **kwargs)

    monkeypatch.setattr(nonsmooth.methods, "simulate", noisy)


def test_compare_keeps_native_banners_off_stdout(capfd, monkeypatch):
    _noisy_simulate(monkeypatch)
    code = cli.main(["compare", "watt", "--t-end", "1", "--h", "0.01", "--backends", "auto,lemke", "--no-reference"])
    out, err = capfd.readouterr()
    assert code == 0, err
    assert "BANNER" not in out and out.startswith("watt: time-stepping")
    assert "NATIVE BANNER (write)" in err and "NATIVE BANNER (printf)" in err
    print("after")  # stdout is restored
    assert capfd.readouterr().out == "after\n"


@pytest.mark.skipif("qpsolvers:highs" not in ns.backends.available(), reason="HiGHS (qpsolvers, highspy) not installed")
def test_compare_with_highs_prints_only_the_table(capfd):
    code = cli.main(["compare", "watt", "--t-end", "0.2", "--h", "0.01", "--backends", "qpsolvers:highs",
                     "--no-reference"])
    out, err = capfd.readouterr()
    assert code == 0, err
    assert "HiGHS" not in out and out.startswith("watt: time-stepping")


def _no_run(monkeypatch):
    """Any simulation is an error: the checks under test must come before the work."""
    import nonsmooth.methods
    import nonsmooth.sweep  # noqa: F401 - the module, whose name the package's function shadows

    def fail(*args, **kwargs):
        raise AssertionError("the command simulated before checking its outputs")

    monkeypatch.setattr(nonsmooth.methods, "simulate", fail)
    monkeypatch.setattr(sys.modules["nonsmooth.sweep"], "sweep", fail)


def test_existing_outputs_are_refused_without_force(capsys, tmp_path, monkeypatch):
    npz = tmp_path / "w.npz"
    npz.write_bytes(b"mine")
    png = tmp_path / "w.png"
    png.write_bytes(b"mine too")
    with monkeypatch.context() as m:
        _no_run(m)
        for argv in (["simulate", "watt", "--out", str(npz)], ["simulate", "watt", "--plot", str(png)],
                     ["compare", "watt", "--plot", str(png)],
                     ["sweep", "watt", "-g", "A=1.1,2", "-g", "B=1,2", "--plot", str(png)]):
            code, out, err = run(capsys, *argv)
            assert code == 1 and "exists; pass --force to overwrite it" in err, (argv, err)
    assert npz.read_bytes() == b"mine" and png.read_bytes() == b"mine too"
    code, out, err = run(capsys, "simulate", "watt", "--h", "0.01", "--t-end", "1", "--out", str(npz), "--force")
    assert code == 0, err
    assert np.load(npz)["x"].shape == (101, 3)


def test_output_directories_are_checked_before_the_run(capsys, tmp_path, monkeypatch):
    _no_run(monkeypatch)
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a directory")
    for argv in (["simulate", "watt", "--out", str(blocker / "sub" / "w.npz")],
                 ["compare", "watt", "--out", str(blocker / "t.md")],
                 ["simulate", "watt", "--plot", str(blocker / "w.png")],
                 ["figures", str(blocker / "figs")], ["demo", "--out", str(blocker)]):
        code, out, err = run(capsys, *argv)
        assert code == 1 and "is a file, not a directory" in err, (argv, err)
    code, out, err = run(capsys, "simulate", "watt", "--out", str(tmp_path))
    assert code == 1 and "--out must end in .npz or .csv" in err
    code, out, err = run(capsys, "simulate", "watt", "--out", str(tmp_path / "d.npz"), "--plot",
                         str(tmp_path / "d.npz"))
    assert code == 1


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root may write anywhere")
def test_unwritable_output_directory_is_refused(capsys, tmp_path, monkeypatch):
    _no_run(monkeypatch)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        code, out, err = run(capsys, "simulate", "watt", "--out", str(locked / "new" / "w.npz"))
        assert code == 1 and "is not writable" in err
    finally:
        locked.chmod(0o700)


def test_missing_matplotlib_is_reported_with_the_install_hint_before_the_run(capsys, tmp_path, monkeypatch):
    _no_run(monkeypatch)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # 'import matplotlib' now raises ImportError
    for argv in (["simulate", "watt", "--plot", str(tmp_path / "w.png")],
                 ["compare", "watt", "--plot", str(tmp_path / "c.png")],
                 ["sweep", "watt", "-g", "A=1.1,2", "-g", "B=1,2", "--plot", str(tmp_path / "s.png")],
                 ["figures", str(tmp_path / "figs")], ["demo", "--out", str(tmp_path / "demo")]):
        code, out, err = run(capsys, *argv)
        assert code == 1, argv
        assert "needs matplotlib, which is not installed; install it with: pip install 'nonsmooth[plot]'" in err
        assert out == ""
    assert os.listdir(tmp_path) == []


def test_figures_writes_the_requested_files(capsys, tmp_path):
    code, out, err = run(capsys, "figures", str(tmp_path), "--only", "friction_laws,sat_vs_sign", "--quick")
    assert code == 0, err
    assert sorted(os.listdir(tmp_path)) == ["friction_laws.png", "sat_vs_sign.png"]
    assert "2 figures in" in out


def test_parse_params_literals_and_strings():
    assert cli.parse_params(["A=2", "x0=[0, 1, 0]", "t_span=(0, 5)", "name=fast"]) == {
        "A": 2, "x0": [0, 1, 0], "t_span": (0, 5), "name": "fast"}
    with pytest.raises(ns.ProblemError, match="NAME=VALUE"):
        cli.parse_params(["=3"])


def test_parse_params_checks_the_defaults_types():
    defaults = {"A": 1.5, "n": 3, "flag": False, "kind": "fast", "box": (0.0, 1.0), "x0": None}
    got = cli.parse_params(["A=2", "n=4.0", "flag=True", "kind=1", "box=[0, 2]", "x0=[1, 2]", "other=True"], defaults)
    assert got == {"A": 2.0, "n": 4, "flag": True, "kind": "1", "box": [0, 2], "x0": [1, 2], "other": True}
    assert isinstance(got["A"], float) and isinstance(got["n"], int)
    assert cli.parse_params(["A=inf"], defaults)["A"] == float("inf")
    for item, match in (("A=True", "A is a number"), ("A=[1]", "A is a number"), ("n=2.5", "n is an integer"),
                        ("n=True", "n is an integer"), ("flag=1", "flag is True or False"),
                        ("box=(0, True)", "box is a sequence of numbers"), ("box=3", "box is a sequence")):
        with pytest.raises(ns.ProblemError, match=match):
            cli.parse_params([item], defaults)


def test_simulate_takes_h_and_theta_from_the_problem_when_not_given(capsys):
    p = ns.get_problem("chua")
    settings = getattr(p, "settings", None) or {}
    code, out, err = run(capsys, "simulate", "chua", "--t-end", "1")
    assert code == 0, err
    h = settings.get("h", 1.0 / cli.DEFAULT_STEPS)
    assert f"h = {h:g}" in out and f"theta = {settings.get('theta', 1.0):g}" in out
    assert "defaults    " in out
    code, out, err = run(capsys, "simulate", "chua", "--t-end", "1", "--h", "0.01", "--theta", "1")
    assert code == 0 and "h = 0.01, theta = 1," in out and "defaults" not in out


def test_a_run_too_big_for_memory_is_refused_with_the_save_every_hint(capsys, tmp_path):
    code, out, err = run(capsys, "simulate", "watt", "--h", "1e-9")
    assert code != 0 and "more than half the memory available" in err and "--save-every" in err
    path = tmp_path / "watt.npz"
    code, out, err = run(capsys, "simulate", "watt", "--h", "1e-3", "--save-every", "1000", "--out", str(path))
    assert code == 0, err
    res = ns.load(path)
    assert res.t.size == len(range(0, 30001, 1000)) and res.meta["options"]["save_every"] == 1000
    code, out, err = run(capsys, "simulate", "watt", "--method", "event", "--save-every", "10")
    assert code != 0 and "--save-every do(es) not apply to --method event" in err


def test_scale_reaches_the_runs_from_the_command_line(capsys, tmp_path):
    """``--scale`` is simulate(scale=) for timestepping and simulate_batch(scale=) for batch; elsewhere refused."""
    path = tmp_path / "watt.npz"
    code, out, err = run(capsys, "simulate", "watt", "--h", "1e-3", "--scale", "0.5", "--out", str(path))
    assert code == 0, err
    assert "scale = 0.5" in out and ns.load(path).meta["options"]["scale"] == 0.5
    code, out, err = run(capsys, "simulate", "watt", "--method", "event", "--scale", "0.5")
    assert code != 0 and "--scale do(es) not apply to --method event" in err
    code, out, err = run(capsys, "simulate", "watt", "--h", "1e-3", "--scale", "-1")
    assert code != 0 and "scale must be a positive finite number" in err
    batch = tmp_path / "b.npz"
    code, out, err = run(capsys, "batch", "drill", "--param", "gamma1=0.1:0.9:2", "--h", "1e-2", "--t-end", "1",
                         "--scale", "-1", "--out", str(batch))
    assert code != 0 and "scale must be a positive finite number" in err
    code, out, err = run(capsys, "batch", "drill", "--param", "gamma1=0.1:0.9:2", "--h", "1e-2", "--t-end", "1",
                         "--scale", "2", "--out", str(batch))
    assert code == 0 and batch.exists(), err


def test_progress_draws_only_when_enabled_and_erases_itself():
    stream = io.StringIO()
    with cli.Progress("working", stream=stream, enabled=True, delay=0.0, interval=0.02) as progress:
        progress.update("working: step 2")
        time.sleep(0.1)
    text = stream.getvalue()
    assert "working: step 2" in text and text.endswith("\r\033[K")
    quiet = io.StringIO()
    with cli.Progress("working", stream=quiet, delay=0.0, interval=0.02):
        time.sleep(0.05)
    assert quiet.getvalue() == ""  # StringIO is not a terminal


@pytest.mark.slow
def test_demo_quick_writes_figures_and_table(capsys, tmp_path):
    code, out, err = run(capsys, "demo", "--out", str(tmp_path), "--quick")
    assert code == 0, err
    files = set(os.listdir(tmp_path))
    for name in ("watt", "drill", "chua"):
        assert {f"{name}.png", f"{name}.npz", f"backends_{name}.png"} <= files
    assert {"backends.md", "backends.csv", "watt_ode45.png", "drill_load_jump.png"} <= files
    assert "The demo wrote" in out and str(tmp_path) in out
    assert open(tmp_path / "backends.md").read().count("| auto") == 3


def test_console_script_smoke():
    script = os.path.join(os.path.dirname(sys.executable), "nonsmooth")
    argv = [script] if os.path.exists(script) else [sys.executable, "-m", "nonsmooth"]
    proc = subprocess.run([*argv, "show", "watt"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "Andronov" in proc.stdout
    proc = subprocess.run([*argv, "show", "nope"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and proc.stderr.startswith("nonsmooth: error: unknown problem") and proc.stdout == ""


def test_sweep_classifies_writes_csv_and_draws_region_map(capsys, tmp_path):
    # the Watt governor: AB = 1.65 > 1 goes to its rest segment (Andronov–Mayer), AB = 0.15 moves away
    csv, png = tmp_path / "s.csv", tmp_path / "s.png"
    code, out, err = run(capsys, "sweep", "watt", "-g", "A=0.3,1.5", "-g", "B=0.5,1.1", "--h", "0.01", "--t-end",
                         "120", "--out", str(csv), "--plot", str(png))
    assert code == 0, err
    import csv as csv_module

    with open(csv, newline="") as fh:
        table = list(csv_module.reader(fh))
    assert table[0] == ["A", "B", "outcome", "failure"] and len(table) == 5
    rows = {(r[0], r[1]): r[2] for r in table[1:]}
    assert rows[("1.5", "1.1")] == "approaches the rest segment" and rows[("0.3", "0.5")] == "moves away"
    assert open(png, "rb").read(4) == b"\x89PNG"
    assert "computed 4, loaded 0" in out and "outcome classify" in out


def test_sweep_store_resumes_and_final_states_print(capsys, tmp_path):
    store = tmp_path / "region.zarr"
    argv = ["sweep", "stiction", "-g", "alpha=1.1,2", "-g", "k=1", "--h", "0.01", "--t-end", "1", "--store",
            str(store), "--chunk-size", "1"]
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    assert "outcome final_state" in out and "computed 2, loaded 0" in out
    # alpha = 2: GLY's static friction holds the block where it started (k x1 = 1.25, at rest)
    line = next(ln for ln in out.splitlines() if ln.split()[:2] == ["2", "1"])
    assert [float(v) for v in line.split()[2:]] == [1.25, 0.0]
    code, out, err = run(capsys, *argv)
    assert code == 0 and "computed 0, loaded 2" in out
    code, out, err = run(capsys, *argv[:-2], "--h", "0.02")
    assert code == 1 and "was made by another sweep" in err and "'h': 0.01" in err


def test_parse_grid_rejects_bad_specs():
    with pytest.raises(ns.ProblemError, match="START:STOP:NUM"):
        cli.parse_grid(["g=0:1"])
    with pytest.raises(ns.ProblemError, match="--grid expects"):
        cli.parse_grid(["g"])


def test_progress_log_erases_the_line_before_printing(capsys):
    stream = io.StringIO()
    progress = cli.Progress("busy", stream=stream, enabled=False)
    progress._drawn = True  # as if the thread had drawn the line
    progress.log("result", "line")
    assert stream.getvalue() == "\r\033[K" and not progress._drawn
    assert capsys.readouterr().out == "result line\n"
    progress.log("again")
    assert stream.getvalue() == "\r\033[K"  # nothing drawn, nothing erased



def test_sweep_sigterm_keeps_finished_chunks_and_the_same_command_resumes(tmp_path):
    zarr = pytest.importorskip("zarr")
    store = tmp_path / "region.zarr"
    argv = [sys.executable, "-m", "nonsmooth", "sweep", "watt", "-g", "A=0.5:3:8", "-g", "B=0.5:3:8", "--h", "1e-4",
            "--t-end", "60", "--chunk-size", "2", "--outcome", "final_state", "--store", str(store)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        done = 0
        while time.monotonic() < deadline and proc.poll() is None and done < 8:
            try:
                done = int(np.sum(zarr.open_group(str(store), mode="r")["done"][...]))
            except Exception:  # not created yet
                pass
            time.sleep(0.01)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130 and "nonsmooth: interrupted" in err
    written = int(np.sum(zarr.open_group(str(store), mode="r")["done"][...]))
    assert 8 <= written < 64
    resumed = subprocess.run(argv, capture_output=True, text=True, timeout=240)
    assert resumed.returncode == 0, resumed.stderr
    assert f"computed {64 - written}, loaded {written}" in resumed.stdout
