# pqlf — the front door. `make run` and `make test` each set themselves up first.
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
DEBS := gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm valgrind
BUILD := build
ARTIFACTS := $(BUILD)/artifacts
SEED ?= 0
# The networks here are tiny: BLAS threads cost more than they bring on a 2-core machine.
export OPENBLAS_NUM_THREADS := 1
export OMP_NUM_THREADS := 1
export MKL_NUM_THREADS := 1

.PHONY: setup debs run test lint train clean help

help:
	@echo "make setup   virtual environment in $(VENV) and the Debian packages (as root)"
	@echo "make run     the main job on the simulated default (train, export, HIL demo)"
	@echo "make test    lint + the whole test suite"
	@echo "make lint    ruff on everything, mypy on controller/ and export/"
	@echo "make train   train the perceptron into $(ARTIFACTS)/perceptron"
	@echo "make clean   remove $(BUILD)/"

setup: $(STAMP) debs

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

debs:
	@scripts/ensure-debs.sh $(DEBS)

train: setup
	$(PY) -m training --out $(ARTIFACTS)/perceptron --json $(ARTIFACTS)/perceptron/summary.json --seed $(SEED)

run: train

lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m mypy controller export

test: setup lint
	$(PY) -m pytest -q

clean:
	rm -rf $(BUILD)
