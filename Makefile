# All set-up lives here: `make train` and `make test` work on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: install train test lint bench clean rliable-env

$(BIN)/activate:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# torch==2.13.0 first: it is the CPU wheel; an unpinned torch would pull a CUDA build.
$(VENV)/.installed: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[test]"
	touch $@

install: $(VENV)/.installed

# rliable, only to check our robust aggregates against it (tests/test_rliable_reference.py):
# its release pins arch 7.2, which needs pandas < 3, so it lives in an environment of its own.
.venv-rliable/.installed:
	$(PY) -m venv .venv-rliable
	.venv-rliable/bin/pip install -q "rliable==1.2.0" "arch==7.2" "pandas<3"
	touch $@

rliable-env: .venv-rliable/.installed

train: install
	$(BIN)/python examples/train.py variant=evad


# Two pytest workers (pytest-xdist), one test file each at a time: the serial suite kept one of
# CI's two cores idle through every subprocess start and single-threaded step.
test: install rliable-env
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q -m "not slow" -n 2 --dist loadfile

bench: install
	$(BIN)/python examples/benchmark_env.py

clean:
	rm -rf $(VENV) .venv-rliable outputs multirun
