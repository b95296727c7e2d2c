"""Pages generated from the installed package at build time (called by conf.py).

Each function writes one Markdown file under ``docs/_generated/`` that a
hand-written page includes. A registered problem without its figure in
``docs/figures/`` stops the build with a message saying how to make it.
"""

from __future__ import annotations

import glob
import os
import re
import textwrap


def _write(path: str, text: str) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    old = open(path, encoding="utf-8").read() if os.path.exists(path) else None
    if old != text:  # keep mtimes stable so incremental builds stay incremental
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def backends_page() -> str:
    from nonsmooth.backends import describe

    lines = ["| backend | installed here | accepts | summary |", "|---|---|---|---|"]
    for r in describe():
        summary = r["summary"] if r["installed"] else (r["install"] or r["summary"])
        lines.append(f"| `{r['name']}` | {'yes' if r['installed'] else 'no'} | {_cell(r['accepts'] or '—')} "
                     f"| {_cell(summary)} |")
    return "\n".join(lines) + "\n"


def _value(v) -> str:
    import numpy as np

    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (tuple, list, np.ndarray)):
        return "(" + ", ".join(f"{float(e):g}" for e in np.asarray(v).ravel()) + ")"
    return "problem default" if v is None else repr(v)


def problems_page(docs_dir: str) -> str:
    from nonsmooth.registry import get_problem, list_problems, problem_parameters

    out = []
    missing = []
    for name in list_problems():
        p = get_problem(name)
        out.append(f"## `{name}`\n\n{p.description}\n")
        if p.equations:
            out.append("```text\n" + textwrap.dedent(p.equations).strip("\n") + "\n```\n")
        rows = ["| parameter | default |", "|---|---|"]
        rows += [f"| `{k}` | {_cell(_value(v))} |" for k, v in problem_parameters(name).items()]
        out.append("\n".join(rows) + "\n")
        out.append(f"Initial state $x_0$ = {_value(p.x0)}, time span {_value(p.t_span)}, "
                   f"system `{type(p.system).__name__}`.\n")
        facts = [k for k in p.facts]
        if facts:
            out.append("Known facts checked by the tests: " + ", ".join(f"`{k}`" for k in facts) + ".\n")
        out.append(f"Reference: {p.reference}\n")
        fig = os.path.join(docs_dir, "figures", f"problem_{name}.png")
        if not os.path.exists(fig):
            missing.append(name)
        out.append(f"```{{figure}} figures/problem_{name}.png\n:width: 95%\n\n"
                   f"`nonsmooth simulate {name} --plot problem_{name}.png`\n```\n")
    if missing:
        raise RuntimeError(
            f"docs/figures has no figure for problem(s) {', '.join(missing)}; "
            f"make them with: nonsmooth figures docs/figures --only {','.join('problem_' + m for m in missing)}"
        )
    return "\n".join(out)


def cli_page() -> str:
    import argparse

    os.environ["COLUMNS"] = "90"  # argparse wraps to the terminal width; fix it for the page
    from nonsmooth.cli import build_parser

    parser = build_parser()
    out = ["```text\n$ nonsmooth --help\n" + parser.format_help().rstrip() + "\n```\n"]
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        out.append(f"## `nonsmooth {name}`\n\n```text\n{p.format_help().rstrip()}\n```\n")
    return "\n".join(out)


_LOCAL_LINK = re.compile(r"(!?)\[([^\]]*)\]\((?!https?://|#)([^)\s]+)\)")


def _plain_local_links(text: str) -> str:
    """``[text](relative/path)`` -> ``text (`relative/path`)``: notes link files outside the docs."""
    return _LOCAL_LINK.sub(lambda m: f"{m.group(2)} (`{m.group(3)}`)", text)


def performance_page(root: str, gen: str) -> str:
    notes = sorted(glob.glob(os.path.join(root, ".notes", "*.md")))
    if not notes:
        return "No measured tables have been recorded in `.notes/` yet.\n"
    out = []
    for path in notes:
        name = os.path.basename(path)
        with open(path, encoding="utf-8") as fh:
            _write(os.path.join(gen, "notes", name), _plain_local_links(fh.read()))
        out.append(f"```{{include}} _generated/notes/{name}\n:heading-offset: 1\n```\n")
    return "\n".join(out)


def figures_page(docs_dir: str) -> str:
    """The paper's figures, in the order :data:`nonsmooth.figures.PAPER_FIGURES` lists them."""
    from nonsmooth.figures import PAPER_FIGURES

    out = []
    for name, (caption, _func) in PAPER_FIGURES.items():
        path = os.path.join(docs_dir, "figures", f"{name}.png")
        if not os.path.exists(path):
            raise RuntimeError(f"docs/figures/{name}.png is missing; make it with: "
                               f"nonsmooth figures docs/figures --only {name}")
        out.append(f"### {caption}\n\n```{{figure}} figures/{name}.png\n:width: 95%\n\n"
                   f"`nonsmooth figures OUTDIR --only {name}`\n```\n")
    return "\n".join(out)


def generate_all(docs_dir: str, root: str) -> None:
    gen = os.path.join(docs_dir, "_generated")
    _write(os.path.join(gen, "backends.md"), backends_page())
    _write(os.path.join(gen, "problems.md"), problems_page(docs_dir))
    _write(os.path.join(gen, "cli.md"), cli_page())
    _write(os.path.join(gen, "performance.md"), performance_page(root, gen))
    _write(os.path.join(gen, "figures.md"), figures_page(docs_dir))


__all__ = ["generate_all"]
