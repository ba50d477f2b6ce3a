# jndlab: every target creates .venv and installs the project from pyproject.toml when needed.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test bench coverage demo validation-stimuli clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	$(PY) -m compileall -q checks jnd quest stimuli experiments analysis  # bytecode now: PYTHONDONTWRITEBYTECODE may forbid writing it later
	$(PY) -m jnd.warmup  # compile the numba functions and the ahead-of-time kernel now, not on the first run (jnd/warmup.py)
	touch $(STAMP)

test: $(STAMP)
	@command -v Xvfb >/dev/null 2>&1 && command -v xdotool >/dev/null 2>&1 || { \
	    echo "make test: the window tests need Xvfb and xdotool (Debian: sudo apt-get install -y xvfb xdotool), or run .ci/run, which installs them"; exit 2; }
	$(PY) -m pytest -n auto --dist worksteal

bench: $(STAMP)
	$(PY) benchmarks/run.py

# Coverage of jndlab fit's 95 % intervals on 100 simulated panels (benchmarks/bench_coverage.py; over an
# hour on 2 cores with 5 observers x 4 sessions, 34 minutes with 2 x 2). make bench lists it without running it.
coverage: $(STAMP)
	$(PY) benchmarks/bench_coverage.py

# The whole pipeline on the embedded default (simulated panel, fit, profile, heat map, quantization,
# simplification); replaces only a previous demo's demo-output/.
demo: $(STAMP)
	$(VENV)/bin/jndlab demo -o demo-output --overwrite

# The validation study's noisy meshes (from ../shared/meshes), for protocols/validation.toml.
validation-stimuli: $(STAMP)
	$(VENV)/bin/jndlab stimulus-set protocols/validation-stimuli.tsv -o protocols/validation-stimuli.tsv --overwrite

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache demo-output
