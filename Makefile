# Set-up, demo, tests and benchmarks. Each target installs what is missing:
# a libLLVM that Dr.Jit accepts (Debian's libllvm19 via apt-get when run as
# root), a virtual environment in .venv and the package with its dev extras.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup llvm demo test bench clean

setup: llvm $(STAMP)

llvm:
	@$(PYTHON) timebound/_llvm.py --ensure

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

demo: setup
	$(PY) -m timebound demo

test: setup
	$(PY) -m pytest -q

bench: setup
	$(PY) -m timebound bench

clean:
	rm -rf $(VENV) out *.egg-info .pytest_cache
