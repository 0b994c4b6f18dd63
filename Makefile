# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
CACHE ?= $(or $(FACT_CACHE),$(HOME)/.cache/fact)
DEMO_SCENE := $(CACHE)/scenes/demo

.PHONY: install demo test test-browser test-slow lint browser-deps clean-cache system-deps eval bench-viewer eval-repair load-viewer evaluation

# libusb-1.0-0 is needed by open3d's wheel; install it when missing (Debian, as root).
system-deps:
	@if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0; then \
	  if command -v apt-get >/dev/null; then \
	    echo "installing libusb-1.0-0 for open3d"; \
	    apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null; \
	  else echo "warning: libusb-1.0 not found; open3d may fail to import"; fi; \
	fi

$(STAMP): pyproject.toml
	@$(MAKE) --no-print-directory system-deps
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch first, pinned: on the project machines this takes the CPU build from local disk,
	# elsewhere a normal torch wheel; the >= range in pyproject then installs nothing more.
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev]'
	$(PY) -c "from fact.features import compile_kernels; compile_kernels()"
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/factviz demo --cache $(CACHE)

test: $(STAMP)
	$(PY) -m pytest -q -m "not slow and not browser"

# Debian's chromium and chromium-driver for the browser tests (never a downloaded browser).
browser-deps:
	@command -v chromium >/dev/null || (apt-get update -qq && apt-get install -y -qq chromium chromium-driver >/dev/null)

# The browser tests build what they drive (the tiny scene; the demo scene into the cache, as `make demo`).
test-browser: $(STAMP) browser-deps
	$(PY) -m pytest -q -m "browser and not slow"

# The slow target also installs the Ray extra (its cluster test starts a head on 127.0.0.1).
test-slow: $(STAMP) browser-deps
	$(PY) -c "import ray" 2>/dev/null || $(PY) -m pip install -q -e '.[ray]'
	$(PY) -m pytest -q -m "slow or browser"

lint: $(STAMP)
	$(VENV)/bin/ruff check fact factviz tests scripts
	$(VENV)/bin/ruff format --check fact factviz tests scripts

# Held-out simulated scenes (scenes/eval/*.yaml and the demo), simulated once into the cache, scored by the
# shipped model against their ground truth: eval/report.json and eval/confusion.png (features cached in
# eval/features; `make eval EVAL_ARGS="--model other.pt"` scores another model on them).
# A second set, scenes/eval/errors/*.yaml, has no registration: every edge carries an error of a uniformly drawn
# class about a random axis (as a poses file with injected errors gives): eight drives and second and third draws of
# the same recipes with fresh seeds (confirm_*.yaml, third_*.yaml); `make eval` scores all 24 into eval/errors.
# A third, eval/real and eval/real_os128: errors of every class injected into real pairs (`fact probe`): the
# HDL-32E pair (scenes/real/hdl32_pair) and the first two Ouster OS1-128 street scans (scenes/real/os128_street).
REAL_PAIR := scenes/real/hdl32_pair
REAL_OS := scenes/real/os128_street
EVAL_RECIPES ?= $(wildcard scenes/eval/*.yaml) factviz/demo.yaml
ERROR_RECIPES ?= $(wildcard scenes/eval/errors/*.yaml)
simulated = $$(for r in $(1); do $(VENV)/bin/fact simulate $$r --cache $(CACHE) | tail -n 1; done)
eval: $(STAMP)
	$(VENV)/bin/fact eval $(call simulated,$(EVAL_RECIPES)) --out eval --features eval/features $(EVAL_ARGS)
	$(VENV)/bin/fact eval $(call simulated,$(ERROR_RECIPES)) --out eval/errors --features eval/errors/features $(EVAL_ARGS)
	$(VENV)/bin/fact probe $(REAL_PAIR)/target.ply $(REAL_PAIR)/source.ply --transform $(REAL_PAIR)/T_target_source.txt \
	  --sensor hdl32 --per-class 20 --baselines --out eval/real $(EVAL_ARGS)
	$(VENV)/bin/fact probe $(REAL_OS)/scan_0.ply $(REAL_OS)/scan_1.ply --transform $(REAL_OS)/T_0_1.txt \
	  --sensor os128 --per-class 20 --baselines --out eval/real_os128 $(EVAL_ARGS)

# The viewer's speed targets on the cached demo scene, in headless chromium: startup, select, snap and a
# whole-scene prediction on an unpredicted copy (minutes); a table on stdout, the numbers in bench_viewer.json.
bench-viewer: $(STAMP) browser-deps
	$(PY) scripts/bench_viewer.py --json bench_viewer.json

# The viewer under load: four headless chromium clients doing random select / snap / re-register / apply / undo /
# redo on the tiny scene for five minutes; latencies, errors, memory growth and the journal's replay in a table,
# everything in load_viewer.json (fails on an error, 20 % memory growth or a replay that differs).
load-viewer: $(STAMP) browser-deps
	$(PY) scripts/load_viewer.py --duration 300 --json load_viewer.json

# What the product's repair does, scored against ground truth, on the demo scene (simulated and scored into the
# cache first, as `make demo`): reports/repair/demo.json and demo.png (reports/README.md says what they hold).
# `make eval-repair EVAL_REPAIR_ARGS="--budget 10"`; more scenes: `factviz eval-repair SCENE...` on folders
# with ground truth and predictions.json (`fact simulate RECIPE` then `fact predict SCENE`).
eval-repair: $(STAMP)
	$(VENV)/bin/factviz eval-repair "$$($(VENV)/bin/factviz demo --no-viewer --cache $(CACHE) | sed -n 's/^demo scene ready: //p')" \
	  --out reports/repair $(EVAL_REPAIR_ARGS)

# The paper's experiments, FACT beside CorAl, the registration residuals and the whole-cloud metrics on the same
# pairs (`fact eval` with no scenes; measurements kept in the cache, so a rerun resumes): the demo's review-budget
# curves with the baselines' orders first (the demo and the held-out registered drives, each scored by the shipped
# model), then reports/EVALUATION.md and reports/evaluation/ (figures, JSON).
# `make evaluation EVALUATION_ARGS=--quick` on small subsets (minutes).
REPAIR_CURVES = reports/repair/demo.json $(foreach r,$(wildcard scenes/eval/*.yaml),reports/repair/eval-$(subst _,-,$(basename $(notdir $(r)))).json)
evaluation: $(STAMP)
	$(VENV)/bin/factviz eval-repair "$$($(VENV)/bin/factviz demo --no-viewer --cache $(CACHE) | sed -n 's/^demo scene ready: //p')" \
	  --out reports/repair
	for s in $(call simulated,$(wildcard scenes/eval/*.yaml)); do \
	  $(VENV)/bin/fact predict $$s && $(VENV)/bin/factviz eval-repair $$s --out reports/repair || exit 1; done
	$(VENV)/bin/fact eval --out reports $(addprefix --repair ,$(REPAIR_CURVES)) --notes reports/evaluation_notes.md \
	  $(EVALUATION_ARGS)

clean-cache:
	rm -rf $(CACHE)/scenes
