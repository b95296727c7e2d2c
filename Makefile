PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test test-fast lint demo docs bench clean

install: $(STAMP)

# Everything: the package editable with every extra, and the dev tools (ruff for `make lint`).
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[all,dev]"
	touch $(STAMP)

test: install
	$(BIN)/python -m pytest -q

# The quick loop while editing: no slow convergence studies, no Sphinx build (markers in tests/conftest.py).
test-fast: install
	$(BIN)/python -m pytest -q -m "not slow and not docs"

# ruff with the configuration in pyproject.toml ([tool.ruff]).
lint: install
	$(BIN)/ruff check .

demo: install
	$(BIN)/nonsmooth demo --out out

docs: install
	$(BIN)/python -m sphinx -W --keep-going -b html docs docs/_build/html

clean:
	rm -rf $(VENV) out docs/_build
