# facemime: `make demo` runs the main job, `make test` runs the tests.
# Both create .venv from pyproject.toml by themselves.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
SHARED ?= ../shared
# The models in ../shared where it exists; elsewhere facemime finds them itself (the
# user cache, then the official addresses).
ifneq ($(wildcard $(SHARED)/models/candide3.wfm),)
export FACEMIME_CANDIDE ?= $(SHARED)/models/candide3.wfm
endif
ifneq ($(wildcard $(SHARED)/models/face_landmarker.task),)
export FACEMIME_LANDMARKER ?= $(SHARED)/models/face_landmarker.task
endif
NPM ?= npm
# The npm tools (package.json: the glTF validator, three.js and esbuild for the viewer)
# are installed where npm exists; without it their tests are skipped.
HAVE_NPM := $(shell command -v $(NPM) 2>/dev/null)

VIEWER_JS := src/facemime/viewer/static/viewer.js

.PHONY: test test-fast demo lint bench clean npm viewer dist

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,demo,ray,live]'
	$(PY) -m pip check
	touch $@

node_modules/.installed: package.json package-lock.json
	$(NPM) ci --no-audit --no-fund
	touch $@

npm: node_modules/.installed

# The viewer's JavaScript: js/viewer.js and three.js from node_modules, bundled by
# esbuild into the package's static files (git-ignored; a wheel built after it has it).
$(VIEWER_JS): node_modules/.installed js/viewer.js js/preview.js
	$(NPM) run build

viewer: $(VIEWER_JS)

# The tests run on every core (pytest-xdist); `pytest` alone runs them one at a time.
test: lint $(if $(HAVE_NPM),viewer)
	$(PY) -m pytest -n auto

# The tests that do not run the landmarker over whole videos (pytest -m "not slow").
test-fast: lint $(if $(HAVE_NPM),viewer)
	$(PY) -m pytest -n auto -m "not slow"

demo: $(VENV)/.installed
	mkdir -p demo
	$(VENV)/bin/facemime models
	$(VENV)/bin/facemime demo -o demo/demo.mp4 --still demo/demo.png

# The wheel and sdist, with the viewer's JavaScript in them (it needs npm).
dist: $(VENV)/.installed viewer
	rm -rf dist
	$(PY) -m build --outdir dist .

# ruff (with RUF100: no stale noqa) and mypy over the package (it ships py.typed).
lint: $(VENV)/.installed
	$(PY) -m ruff check src tests benchmarks tools
	$(PY) -m mypy

bench: $(VENV)/.installed
	$(PY) benchmarks/bench_track.py
	$(PY) benchmarks/bench_fit.py
	$(PY) benchmarks/bench_render.py
	$(PY) benchmarks/bench_export.py

clean:
	rm -rf $(VENV) demo dist build .pytest_cache .ruff_cache .hypothesis node_modules src/facemime/viewer/static
