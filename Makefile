PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test test-fast demo docs bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[all]"
	touch $(STAMP)

test: install
	$(BIN)/python -m pytest -q

# The quick loop while editing: no slow convergence studies, no Sphinx build (markers in pyproject.toml).
test-fast: install
	$(BIN)/python -m pytest -q -m "not slow and not docs"

demo: install
	$(BIN)/nonsmooth demo --out out

docs: install
	$(BIN)/python -m sphinx -W --keep-going -b html docs docs/_build/html

clean:
	rm -rf $(VENV) out docs/_build
