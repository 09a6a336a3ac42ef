# pqlf — the front door. `make run` and `make test` each set themselves up first.
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
DEBS := gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm valgrind clang-format
BUILD := build
ARTIFACTS := $(BUILD)/artifacts
PACKAGES := controller export hil evaluation training sim_stub pqlf
SEED ?= 0
# The networks here are tiny: BLAS threads cost more than they bring on a 2-core machine.
export OPENBLAS_NUM_THREADS := 1
export OMP_NUM_THREADS := 1
export MKL_NUM_THREADS := 1

.PHONY: setup debs run test test-fast lint format train clean help attack-matrix

help: ## this list: every target, what it does
	@grep -E '^[a-z][a-z-]*:.*## ' $(MAKEFILE_LIST) | sed -E 's/^([a-z-]+):.*## (.*)/  make \1\t\2/' | expand -t 18

setup: $(STAMP) ## the virtual environment in .venv (no root needed; `make debs` adds the firmware tools)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

# only what builds or runs firmware needs them (make firmware, test, bench): installed as root with
# apt-get, otherwise one line with the install command (make firmware and make test stop there, make bench
# goes on and reports the figures it could not measure)
debs: ## the Debian packages (cross gcc, QEMU, valgrind, clang-format) when root; otherwise the command that installs them
	@scripts/ensure-debs.sh $(DEBS)

train: setup ## train the perceptron into build/artifacts/perceptron (SEED=N)
	$(PY) -m training --out $(ARTIFACTS)/perceptron --json $(ARTIFACTS)/perceptron/summary.json --seed $(SEED)

# the main job: train, export, then a short HIL demo on the virtual CAN bus. Needs Python only: without
# the cross toolchain the export skips the Cortex-M sizes, and the end says which checks did not run.
HAVE_ARM = $(shell command -v arm-none-eabi-gcc 2>/dev/null)
run: export ## the main job on the simulated default: train, export, a 3-trial HIL demo on virtual CAN
	$(PY) -m hil --world free --obstacles 50 --trials 3 --link can --policy fixed --model $(ARTIFACTS) \
	  --json $(BUILD)/run/hil-demo.json --no-progress
	@echo "firmware checks not run by make run: host C, sanitisers and QEMU Cortex-M4 against the Python" \
	  "reference (make firmware)$(if $(HAVE_ARM),,; Cortex-M4/M0 flash/RAM sizes (no arm-none-eabi-gcc))." \
	  "Enable: $(if $(HAVE_ARM),,sudo apt-get install -y $(DEBS) && )make firmware"

# the hand-written C (export/c/src: what firmware copies; export/c/harness: what builds and measures it),
# formatted by .clang-format; the generated C is not
C_SOURCES := $(wildcard export/c/src/*.[ch] export/c/harness/*.[ch])
CLANG_FORMAT ?= clang-format
NEED_CLANG_FORMAT = @command -v $(CLANG_FORMAT) >/dev/null || { echo "pqlf: $(CLANG_FORMAT) not found:" \
	  "sudo apt-get install -y clang-format (or make debs)" >&2; exit 1; }

lint: setup ## ruff on everything, mypy --strict on every package, clang-format on the hand-written C
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m mypy $(PACKAGES)
	$(NEED_CLANG_FORMAT)
	$(CLANG_FORMAT) --dry-run --Werror $(C_SOURCES)

format: ## clang-format the hand-written C of export/c/ in place (ruff format does the Python)
	$(NEED_CLANG_FORMAT)
	$(CLANG_FORMAT) -i $(C_SOURCES)

test: setup debs-required lint ## lint + the whole test suite (what CI runs; the firmware tests need the Debian packages)
	$(PY) -m pytest -q

test-fast: setup ## the tests not marked slow (under 2 minutes): for the edit-test loop, not instead of make test
	$(PY) -m pytest -q -m "not slow"

clean: ## remove build/
	rm -rf $(BUILD)

# --- export and firmware -------------------------------------------------------------
EXPORT_MODEL := $(ARTIFACTS)/perceptron
FIRMWARE := $(BUILD)/firmware
.PHONY: export firmware debs-required FORCE

debs-required: ## the Debian packages as for `make debs`, but stops when they cannot be installed
	@scripts/ensure-debs.sh --require $(DEBS)

# A model is made with a seed and a config: it is remade when either (or the training code) changes,
# never reused from another seed. made-with.txt holds them, rewritten only when they differ.
TRAIN_STAMP := $(EXPORT_MODEL)/made-with.txt
$(TRAIN_STAMP): FORCE
	@scripts/write-if-changed.sh $@ "seed=$(SEED)"
$(EXPORT_MODEL)/model.json: $(TRAIN_STAMP) $(wildcard training/*.py) controller/steering.py | setup
	$(MAKE) --no-print-directory train
FORCE:

# ONNX, fixed_point.json, pqlf_model.h, the kernel and manifest.json into $(ARTIFACTS)/ (the Cortex-M
# sizes in the manifest need arm-none-eabi-gcc: skipped without it)
export: setup $(EXPORT_MODEL)/model.json ## ONNX, fixed-point JSON, C header + kernel, manifest into build/artifacts/
	$(PY) -m export --model $(EXPORT_MODEL) --out $(ARTIFACTS) $(if $(HAVE_ARM),,--no-firmware)

# host runner, Cortex-M4/M0 builds, QEMU image into $(FIRMWARE)/, checked against the Python reference
firmware: debs-required export ## host runner, Cortex-M4/M0 builds, QEMU image; all checked against the Python reference
	$(PY) -m export.build --artifacts $(ARTIFACTS) --out $(FIRMWARE) \
	  $$(test -f $(EXPORT_MODEL)/dataset.csv && echo --dataset $(EXPORT_MODEL)/dataset.csv)

# --- latency benchmark ---------------------------------------------------------------
BENCH := $(BUILD)/bench
.PHONY: bench

# --realtime: the 100 ms loop (only the loop) under SCHED_FIFO, as deployed; without the privilege it
# falls back to the default scheduler and says so. `make bench BENCH_FLAGS=` measures without it.
BENCH_FLAGS ?= --realtime

# per-step latency of every policy backend x link codec, the bare onnxruntime call, the real 100 ms
# loop (600 ticks, ~60 s), flash/RAM and instructions per inference -> $(BENCH)/latency.json + .md
bench: debs export ## the latency benchmark into build/bench/ (latency.json, latency.md)
	$(PY) -m hil.latency --artifacts $(ARTIFACTS) --work $(BENCH) --json $(BENCH)/latency.json $(BENCH_FLAGS)

# --- HIL bench -----------------------------------------------------------------------
HIL := $(BUILD)/hil
.PHONY: hil

# a short lockstep demo over virtual CAN (fixed policy, recorded; make run's demo is build/run/), the lockstep speed of plant + CAN +
# fixed-point controller, and a 60 s real-time run (period error, long loops) -> $(HIL)/*.json
hil: export ## HIL demo over virtual CAN (recorded, plotted), lockstep speed, 60 s real-time check
	$(PY) -m hil --world free --obstacles 50 --trials 3 --link can --policy fixed --model $(ARTIFACTS) --json $(HIL)/demo.json \
	  --record $(HIL)/demo.blf --plot $(HIL)/plots --no-progress
	$(PY) -m hil.speed --ticks 5000 --model $(ARTIFACTS) --json $(HIL)/speed.json
	$(PY) -m hil.timing --ticks 600 --link can --model $(ARTIFACTS) --json $(HIL)/realtime.json

# --- the paper's evaluation ----------------------------------------------------------
PAPER := $(BUILD)/paper
# where the trials run: process, dask:local or dask:tcp://HOST:PORT (README, "Across machines")
EXECUTOR ?= process
.PHONY: paper

# train perceptron, Q-learning, PQLF, pqlf-paper (+ Table 12's variants of both, Fig. 5's training seeds), run
# every method (learned ones as deployed and ablated) on the nine configurations x 30 evaluation seeds and the
# claim's methods on 30 confirmation seeds, write Tables 2-6, 11, 12, failures, Figs. 5, 7-13 and report.md;
# then the trained PQLF network through the export path and its checks (ONNX parity, host C, QEMU M4)
paper: setup debs-required ## the paper's evaluation: train QL/PQLF, every method x 9 configurations, report into build/paper/
	$(PY) -m evaluation --trials 30 --workers 2 --executor $(EXECUTOR) --out $(PAPER)
	$(PY) -m export --model $(PAPER)/models/pqlf --out $(PAPER)/pqlf_artefacts
	$(PY) -m export.build --artifacts $(PAPER)/pqlf_artefacts --out $(PAPER)/pqlf_firmware

# after make paper: the shipped PQLF network in every main trial (nine configurations x evaluation seeds 0-29)
# over virtual CAN, by the Python controller and the C step (SIL, every tick recorded), the recorded ticks replayed
# on QEMU's Cortex-M4 and Cortex-M0 (PIL, one boot per batch); per configuration the successes beside the
# evaluation's and the ticks whose command differs from the model's (none) -> firmware_check.json + .md.
# QUICK=1: the sample instead (30 Random100 trials in SIL, the first 5 in PIL lockstep on the M4 over serial).
.PHONY: paper-firmware
paper-firmware: setup debs-required ## after make paper: the shipped PQLF in every main trial, SIL and PIL on M4 and M0 (QUICK=1: a sample)
	$(PY) -m hil.firmware.check --model $(PAPER)/pqlf_artefacts --evaluation $(PAPER)/trials.csv \
	  --json $(PAPER)/firmware_check.json $(if $(QUICK),--quick)

# after make paper: what the sonar floor rule costs. The shipped PQLF and the table-only controller on the main
# trials (nine configurations x evaluation seeds 0-29) with the ideal sensor, the XL floor (20 cm) and the HRLV
# floor (30 cm), in the plant and in the controller -> $(PAPER)/floors/floors.md + floors.json
.PHONY: sonar-floors
sonar-floors: setup ## after make paper: PQLF and the table with the XL and HRLV sonar floors -> build/paper/floors/
	$(PY) -m evaluation.floors --models $(PAPER)/models --out $(PAPER)/floors --trials 30 --workers 2

# --- fault matrix and fuzzing -------------------------------------------------------------------
FUZZ := $(BUILD)/fuzz
FUZZ_INPUTS ?= 1000000
.PHONY: fuzz fault-matrix

# every decoder and every link's receive path, FUZZ_INPUTS seeded inputs each (valid, mutated, foreign,
# garbage, interleaved); 0 escapes or it fails -> $(FUZZ)/fuzz.json (~5 min)
fuzz: setup ## fuzz every decoder and link receive path, 10^6 inputs each, 0 escapes -> build/fuzz/
	$(PY) -m hil.fuzz --inputs $(FUZZ_INPUTS) --seed $(SEED) --json $(FUZZ)/fuzz.json

# every fault kind x link in lockstep: ticks to STOP, to resume, escapes -> $(HIL)/fault_matrix.json + .md
fault-matrix: setup ## every fault kind x link in lockstep: ticks to STOP/resume, escapes -> build/hil/
	$(PY) -m hil.fault_matrix --json $(BUILD)/hil/fault_matrix.json

attack-matrix: setup ## every attack x secured link, Python and C step (host): frames accepted, ticks of motion, STOP/resume -> build/hil/
	$(PY) -m hil.attacks --firmware python host --out $(BUILD)/hil/attack_matrix.json

# --- the controller step in C (SIL) ---------------------------------------------------------------

.PHONY: sil-equivalence sil-lib

SIL_TICKS ?= 1000000

sil-equivalence: setup ## C step vs Python Controller: 10^6 ticks each of faulty CAN and serial traffic, plain and keyed with attacks, + 30 Free-50 trials SIL and PIL (M4, M0), 0 differences
	$(PY) -m hil.firmware.oracle --ticks $(SIL_TICKS) --trials 30 --seed $(SEED) --json $(BUILD)/firmware/sil_can.json
	$(PY) -m hil.firmware.oracle --ticks $(SIL_TICKS) --link serial --trials 30 --trials-firmware qemu-m4 --seed $(SEED) \
		--json $(BUILD)/firmware/sil_serial_pil.json
	$(PY) -m hil.firmware.oracle --ticks 10000 --link serial --trials 30 --trials-firmware qemu-m0 --seed $(SEED) \
		--json $(BUILD)/firmware/sil_serial_pil_m0.json
	$(PY) -m hil.firmware.oracle --ticks $(SIL_TICKS) --keyed --seed $(SEED) --json $(BUILD)/firmware/sil_can_keyed.json
	$(PY) -m hil.firmware.oracle --ticks $(SIL_TICKS) --link serial --keyed --seed $(SEED) \
		--json $(BUILD)/firmware/sil_serial_keyed.json

sil-lib: setup ## the C controller step as a shared library for `python -m controller --firmware host` (kernel of build/artifacts if exported)
	$(PY) -m export.controller_sil --out $(BUILD)/firmware/sil $(if $(wildcard $(ARTIFACTS)/pqlf_model.h),--kernel $(ARTIFACTS))
