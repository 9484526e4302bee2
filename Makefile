# facemime: `make demo` runs the main job, `make test` runs the tests.
# Both create .venv from pyproject.toml by themselves.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
SHARED ?= ../shared
export FACEMIME_CANDIDE ?= $(SHARED)/models/candide3.wfm

.PHONY: test demo lint bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	$(PY) -m pip check
	touch $@

test: $(VENV)/.installed
	$(PY) -m ruff check src tests benchmarks tools
	$(PY) -m pytest

demo: $(VENV)/.installed
	mkdir -p demo
	$(VENV)/bin/facemime models
	$(VENV)/bin/facemime demo -o demo/demo.mp4 --still demo/demo.png

lint: $(VENV)/.installed
	$(PY) -m ruff check src tests benchmarks tools

bench: $(VENV)/.installed
	$(PY) benchmarks/bench_track.py
	$(PY) benchmarks/bench_fit.py
	$(PY) benchmarks/bench_render.py

clean:
	rm -rf $(VENV) demo .pytest_cache .ruff_cache .hypothesis
