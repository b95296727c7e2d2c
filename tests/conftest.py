"""The suite's markers, registered here so that they are known wherever ``tests/`` is run from.

pyproject.toml adds ``--strict-markers`` when it is there (a clone); from a copy of ``tests/``
alone, against an installed package, the markers are still known and nothing warns.
"""

MARKERS = (
    "slow: long convergence studies (run in CI, deselect with -m 'not slow')",
    "docs: builds the Sphinx documentation from docs/ (deselect with -m 'not docs')",
)


def pytest_configure(config):
    for marker in MARKERS:
        config.addinivalue_line("markers", marker)
