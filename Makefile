# The two commands of the README: `make demo` and `make test`. Both create .venv and install what is needed.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast install lint docs clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

# torch is pinned to the CPU build that the machines carry (a plain `torch` pulls a multi-GB CUDA build).
$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[test,mesh,ray]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/lgp-binpick demo

# pytest's exit code 5 (no tests collected) is not a failure of the suite. Two workers (pytest-xdist): the
# machines have two cores, and every test is independent of the others' order.
test: $(STAMP)
	$(PY) -m pytest -q -n 2 tests; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

# The unit tests alone (tests/unit): no whole episodes, no examples.
test-fast: $(STAMP)
	$(PY) -m pytest -q -n 2 tests/unit; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

# The API reference from the docstrings (pdoc, the extra lgp-binpick[docs]), offline, into build/docs/.
DOCS_STAMP := $(VENV)/.docs-installed
$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install -q -e ".[docs]"
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	$(PY) docs/make_api.py build/docs

lint: $(STAMP)
	$(VENV)/bin/ruff check lgp_binpick tests examples problems

clean:
	rm -rf $(VENV) build *.egg-info
