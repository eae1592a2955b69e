# Two commands set everything up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test docs lint bench map clean

# the compiled certificate (cpp/) is built by the install: a C++17 compiler is needed, CMake and
# the headers come from the package registry
$(STAMP): pyproject.toml CMakeLists.txt $(wildcard cpp/*.cpp cpp/*.hpp)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[sim,dev]"
	touch $(STAMP)

demo: $(STAMP)
	MUJOCO_GL=egl $(PY) -m hqp_hybrid.cli demo

test: $(STAMP)
	MUJOCO_GL=egl $(PY) -m pytest -q

docs: $(STAMP)
	$(PY) docs/make_api.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) benchmarks/tick.py

# the binding-limit map (both robots, every cap and frequency, three variants: ≈ 30 min on two
# cores); MAP_ARGS narrows it, e.g. MAP_ARGS="--robots panda --freqs 1.0"
map: $(STAMP)
	MUJOCO_GL=egl $(PY) benchmarks/limits_map.py --out out/limits_map $(MAP_ARGS)

clean:
	rm -rf $(VENV) build *.egg-info docs/api
