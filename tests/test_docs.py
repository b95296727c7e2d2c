"""The documentation cannot rot.

It builds with warnings as errors, lists every module, has a figure for every registered
problem, and the docstring examples run.
"""

import doctest
import importlib
import os
import pkgutil
import re
import subprocess
import sys

import pytest

import nonsmooth
from nonsmooth.figures import PAPER_FIGURES
from nonsmooth.registry import BUILTIN, list_problems

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = os.path.join(ROOT, "docs")


def needs_source(*paths: str):
    """Skip unless ``paths`` (relative to the repository root) exist: run from a clone, not an installed package."""
    missing = [p for p in paths if not os.path.exists(os.path.join(ROOT, p))]
    return pytest.mark.skipif(bool(missing), reason=f"needs the source tree: {', '.join(missing)} not found beside "
                                                    f"tests/ in {ROOT} (run the tests from a clone of the repository)")


needs_readme = needs_source("README.md")
needs_docs = needs_source("docs/conf.py")


def public_modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages(nonsmooth.__path__, "nonsmooth.")
             if not any(part.startswith("_") for part in m.name.split("."))]
    names += ["nonsmooth"] + [f"nonsmooth.problems.{target.split(':')[0]}" for target in BUILTIN.values()]
    return sorted(set(names))


@needs_readme
def test_readme_keeps_the_two_fresh_clone_commands():
    readme = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    assert re.search(r"^\s+make demo\b", readme, re.M) and re.search(r"^\s+make test\b", readme, re.M)


@needs_docs
def test_api_reference_lists_every_public_module():
    api = open(os.path.join(DOCS, "api.md"), encoding="utf-8").read()
    listed = set(re.findall(r"^\s+(nonsmooth(?:\.\w+)+)\s*$", api, re.M))
    modules = set(public_modules()) - {"nonsmooth"}  # the package re-exports; its names are documented in place
    missing = sorted(modules - listed)
    assert not missing, f"add these modules to docs/api.md: {missing}"
    stale = sorted(listed - modules)
    assert not stale, f"docs/api.md lists modules that do not exist: {stale}"


@needs_docs
def test_every_registered_problem_and_paper_figure_has_its_png():
    names = [f"problem_{n}" for n in list_problems()] + list(PAPER_FIGURES)
    missing = [n for n in names if not os.path.exists(os.path.join(DOCS, "figures", f"{n}.png"))]
    assert not missing, f"make them with: nonsmooth figures docs/figures --only {','.join(missing)}"


@pytest.mark.parametrize("module_name", public_modules())
def test_docstring_examples_run(module_name):
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:  # an optional solver package that is not installed
        pytest.skip(f"{module_name} needs a missing package: {exc}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False,
                             report=True)
    assert result.failed == 0, f"{result.failed} of {result.attempted} doctest examples failed in {module_name}"


@pytest.mark.docs
@needs_docs
def test_sphinx_build_has_no_warnings(tmp_path):
    """``make docs`` in a temporary output directory: ``sphinx -W`` fails on any warning."""
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", "-d", str(tmp_path / "doctrees"),
         DOCS, str(tmp_path / "html")],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    html = (tmp_path / "html" / "problems.html").read_text(encoding="utf-8")
    for name in list_problems():
        assert f"problem_{name}.png" in html
    backends = (tmp_path / "html" / "backends.html").read_text(encoding="utf-8")
    assert "closed_form" in backends and "installed here" in backends


#: Files a page's examples write (checked after they ran).
WRITES = {"docs/first_hour.md": {"oscillator.png", "oscillator.npz", "oscillator.csv"},
          "docs/batch.md": {"drill_batch.png"}, "docs/results.md": {"watt.npz", "watt.csv"},
          "docs/sweeps.md": {"watt_region.zarr"}}


@pytest.mark.parametrize("page", [pytest.param(page, marks=needs_source(page))
                                  for page in ["README.md", "docs/getting_started.md", "docs/systems.md",
                                               "docs/first_hour.md", "docs/batch.md", "docs/sweeps.md",
                                               "docs/results.md",
                                               "docs/event.md", "docs/timestepping.md"]])
def test_code_examples_in_pages_run(page, tmp_path, monkeypatch):
    """Every ```python block of the page, in order, in one namespace (in a scratch directory)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    text = open(os.path.join(ROOT, page), encoding="utf-8").read()
    blocks = re.findall(r"^```python\n(.*?)^```", text, re.M | re.S)
    assert blocks, f"{page} has no python example"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__main__"}  # as a script run by python
    for i, block in enumerate(blocks):
        # each block from a file, as a user's script would be (numba's cache=True needs a source file)
        script = tmp_path / f"{os.path.basename(page).replace('.', '_')}_{i}.py"
        script.write_text(block, encoding="utf-8")
        exec(compile(block, str(script), "exec"), namespace)  # noqa: S102 - our own documentation
    plt.close("all")
    res = namespace.get("res")
    if res is not None:
        assert res.success
    assert WRITES.get(page, set()) <= set(os.listdir(tmp_path))
