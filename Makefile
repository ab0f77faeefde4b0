# nrtool — one-command setup, test, demo, lint and benchmarks.
# Everything installs into .venv in the repository root; torch is pinned by constraints.txt
# (on these machines torch==2.13.0 is a CPU build on local disk).

PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
NRTOOL := $(VENV)/bin/nrtool
STAMP  := $(VENV)/.installed-dev
DEMO   := reports/runs/demo
export MPLBACKEND := Agg

.PHONY: setup test test-slow test-all demo lint bench peers hostile reproduce reproduce-quick browser clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip

$(STAMP): pyproject.toml constraints.txt | $(PY)
	$(PIP) install -q -c constraints.txt -e ".[dev,distributed]"
	@touch $(STAMP)

setup: $(STAMP)  ## create .venv and install nrtool with its dev tools (idempotent)

test: $(STAMP)  ## the fast suite (everything not marked slow); about 2 minutes on 2 cores (goal: 3 at most)
	$(PY) -m pytest -q -m "not slow and not gpu" -n 2 --dist loadfile

test-slow: $(STAMP)  ## the slow tests only
	$(PY) -m pytest -q -m "slow and not gpu" -n 2 --dist loadfile

test-all: $(STAMP)
	$(PY) -m pytest -q -m "not gpu"

demo: $(STAMP)  ## the pipeline on bundled data: emulate, inspect, SNN + decoder, one closed-loop trial
	$(NRTOOL) emulate datasets/synthetic/looming_box.mp4 -o $(DEMO)/looming_box_m1.h5 \
	    --method M1 --preview $(DEMO)/looming_box_m1_preview.mp4 --force
	$(NRTOOL) inspect $(DEMO)/looming_box_m1.h5
	$(NRTOOL) snn $(DEMO)/looming_box_m1.h5 -o $(DEMO)/looming_box_snn.h5 --plot $(DEMO)/snn_plots --force
	$(NRTOOL) replay-trial --scenario 12 --feedback snn --seed 0 \
	    -o $(DEMO)/trial_s12_snn --force
	@echo "demo outputs in $(DEMO)/"

lint: $(STAMP)  ## ruff + mypy + import contracts
	$(VENV)/bin/ruff format --check nrtool tests
	$(VENV)/bin/ruff check nrtool tests
	$(VENV)/bin/mypy nrtool
	$(VENV)/bin/lint-imports

bench: $(STAMP)  ## benchmarks (not timed tests): each against a same-run baseline
	$(NRTOOL) bench emulate
	$(NRTOOL) bench ingest
	$(NRTOOL) bench snn
	$(NRTOOL) bench trial
	$(NRTOOL) bench startup

# Peer simulators for `nrtool bench snn --peer` (issue 11): BindsNET's metadata asks for a newer
# torch and torchvision, gymnasium, …; its network and encoding modules need only torch and numpy,
# so it goes in with --no-deps next to the pinned torch (requirements-peers.txt). Idempotent.
peers: $(STAMP)  ## BindsNET for `nrtool bench snn --peer bindsnet` (pip --no-deps, torch stays pinned)
	$(PIP) install -q --no-deps -c constraints.txt -r requirements-peers.txt

# The paper, regenerated (issue 10): every recipe of recipes/paper/ through nrtool run, then
# nrtool report paper. Closed-loop recipes use all cores (JOBS) and ENGINE (local or ray);
# compute_times runs alone (--jobs 1) so that its stage times are not shared with other trials.
# ENGINE=ray ADDRESS=HOST:PORT runs the closed-loop recipes on an existing Ray cluster.
# Recipes whose inputs are real recordings need ../shared/realdata and are skipped without it.
PAPER_TRIALS := testing seeds_s31 methods_s30 decoding_s25 unseen_grid real testing_tuned unseen_grid_tuned real_tuned testing_narrow unseen_grid_narrow real_narrow
PAPER_REAL   := real_vs_emulated
PAPER_OFFLINE := methods_offline
JOBS   ?= $(shell nproc 2>/dev/null || echo 2)
ENGINE ?= local
REALDATA := ../shared/realdata

define paper_runs
	@set -e; for r in $(PAPER_TRIALS); do \
	  echo "== nrtool run recipes/paper/$$r.toml $(1)"; \
	  $(NRTOOL) run recipes/paper/$$r.toml $(1) --jobs $(JOBS) --engine $(ENGINE) $(if $(ADDRESS),--address $(ADDRESS)) --quiet; done
	$(NRTOOL) run recipes/paper/compute_times.toml $(1) --jobs 1 --quiet
	$(NRTOOL) run recipes/paper/$(PAPER_OFFLINE).toml $(1) --quiet
	@if [ -d $(REALDATA) ]; then $(NRTOOL) run recipes/paper/$(PAPER_REAL).toml $(1) --quiet; \
	  else echo "warning: $(REALDATA) not found: recipes/paper/$(PAPER_REAL).toml skipped"; fi
endef

reproduce-quick: $(STAMP)  ## every paper recipe's quick variant + nrtool report paper (≤ 15 min on 2 cores)
	$(call paper_runs,--quick)
	$(NRTOOL) report paper --quick recipes/paper/*.toml -o reports/paper-quick --force

# The report also lists and copies the nrtool tune studies found under reports/runs/tune_*
# (nrtool tune recipes/tune_task1.toml and recipes/tune_real.toml register the tuned sets).
reproduce: $(STAMP)  ## the paper's full protocol (≈ 4000 runs) + nrtool report paper into reports/paper/
	$(call paper_runs,)
	$(NRTOOL) report paper recipes/paper/*.toml $(wildcard reports/runs/tune_*) -o reports/paper --force
	$(PY) -m nrtool.reporting.readme README.md reports/paper/tables.md

browser:  ## Debian's Chromium for the report's browser test (slow tests), when missing
	@command -v chromium >/dev/null 2>&1 || (command -v apt-get >/dev/null 2>&1 && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null) || \
	  echo "warning: chromium not installed: the report's browser test will skip"

hostile: $(STAMP)  ## hostile-input harness (issue 9): every bad input one clean line, capped memory
	$(PY) benchmarks/hostile.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
