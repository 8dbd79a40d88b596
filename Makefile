# Markerless Mocap — the two commands a newcomer runs: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# Second environment: Python 3.13 + bpy 5.3 (what Blender 5.1-5.3 run), for `make test`.
# PYTHON313 defaults to the first Python 3.13 found (PATH, then pyenv's versions).
ifeq ($(origin PYTHON313), undefined)
PYTHON313 := $(shell for p in python3.13 $$HOME/.pyenv/versions/3.13*/bin/python3.13 /usr/local/bin/python3.13 /usr/bin/python3.13; do $$p -c 'import sys; assert sys.version_info[:2] == (3, 13)' >/dev/null 2>&1 && { echo $$p; break; }; done)
endif
VENV313  ?= .venv313
PY313    := $(VENV313)/bin/python
STAMP313 := $(VENV313)/.installed

# OpenCV builds that install the same cv2 package as opencv-python-headless: removed first so
# an older environment (opencv-contrib-python-headless) is not left with two of them.
OTHER_OPENCV := opencv-contrib-python-headless opencv-contrib-python opencv-python

.PHONY: env env313 lint test test311 test313 test-quick demo bench bench-batch extension clean

env: $(STAMP)

$(STAMP): requirements-dev.txt requirements-detector.txt
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "Python 3.11 is needed (Blender 4.2-5.0 bundle 3.11; bpy wheels are cp311): set PYTHON=python3.11"'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	-@$(PY) -m pip uninstall -q -y $(OTHER_OPENCV) 2>/dev/null
	$(PY) -m pip install -q -r requirements-dev.txt
	$(PY) -m pip install -q --no-deps -r requirements-detector.txt
	@touch $(STAMP)

env313: $(STAMP313)

$(STAMP313): requirements-313.txt
	@test -n "$(PYTHON313)" || { echo "Python 3.13 not found (Blender 5.1-5.3 bundle 3.13; bpy 5.3 wheels are cp313): set PYTHON313=/path/to/python3.13"; exit 1; }
	$(PYTHON313) -m venv $(VENV313)
	$(PY313) -m pip install -q --upgrade pip
	-@$(PY313) -m pip uninstall -q -y $(OTHER_OPENCV) 2>/dev/null
	$(PY313) -m pip install -q -r requirements-313.txt
	@touch $(STAMP313)

# The whole suite on bpy 4.5 / Python 3.11 / NumPy 1.26, then on bpy 5.3 / Python 3.13 /
# NumPy 2 the tests marked `both_pythons` (the Blender-facing files, the extension install and
# the cheap NumPy-heavy core files: tests/conftest.py says which and why).
test: test311 test313

test311: env lint
	$(PY) -m pytest -q --rootdir=tests tests

# The engine's tests alone (tests/core, without the `slow` ones) in .venv (Python 3.11):
# under a minute (44 s on the loaded 2-core machine), for the edit-test loop.  tests/blender and tests/e2e only run in `make test`.
test-quick: env
	$(PY) -m pytest -q --rootdir=tests -m "not slow" tests/core

# ruff with ruff.toml's rules, on the whole tree (part of `make test`)
lint: env
	$(VENV)/bin/ruff check .

test313: env313
	$(PY313) -m pytest -q --rootdir=tests -m both_pythons tests

demo: env
	$(PY) cli.py demo --out out

bench: env
	$(PY) bench/bench.py $(BENCH_ARGS)

# cli.py batch: the same takes on 1 worker, then 2 (bench/batch_bench.py --help)
bench-batch: env
	$(PY) bench/batch_bench.py $(BENCH_ARGS)

# One zip per platform in dist/ (each with SciPy for Python 3.11 and 3.13, OpenCV, and the
# person detector for 3.11: mediapipe and requirements-detector.txt).
extension: env
	$(PY) tools/build_extension.py

clean:
	rm -rf out dist build .pytest_cache
