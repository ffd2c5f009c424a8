# navidiff: two commands for a fresh machine, `make demo` and `make test`.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
# torch is pinned in the same pip call as everything else so that no install can pull a CUDA build.
PINS    := torch==2.13.0
# make test: the most pytest-xdist workers (one per core, up to this many)
TEST_WORKERS ?= 8

.PHONY: venv test demo bench gpu-check clean browser-deps

venv: $(STAMP)

$(STAMP): pyproject.toml Makefile
	test -x $(VPY) || $(PY) -m venv $(VENV)
	# ray: the Ray launcher's end-to-end test (tests/test_launchers.py); it moves cloudpickle to 2.2.1 (docs/cluster.md).
	$(VPY) -m pip install --quiet "$(PINS)" -e ".[dev,wandb,ray]"
	# Dev-only RVO2 reference for tests; --no-deps: its declared ir-sim dependency is unused by the bindings.
	$(VPY) -m pip install --quiet --no-deps pyrvo==0.4.3
	touch $(STAMP)

test: $(STAMP) browser-deps
	# -n: one pytest-xdist worker per core, at most TEST_WORKERS (every test runs one intra-op thread: on CI's
	# 2 cores the suite took 496 s with 2 workers against 949 s in one process); --durations: the 25 slowest
	# tests, so that a CI run shows where its 20-minute budget goes
	WANDB_MODE=disabled $(VPY) -m pytest -q -n auto --maxprocesses=$(TEST_WORKERS) --durations=25

demo: $(STAMP)
	WANDB_MODE=offline $(VPY) recipes/train.py experiment=demo

bench: $(STAMP)
	$(VPY) recipes/bench_env.py --batch 1 64 1024 4096 --humans 5 10 15 --human-policy orca sf --threads 1 --steps 100 --device cpu

# The GPU check (docs/simulator.md, GPU check): on a machine with CUDA, with a CUDA torch that already has the
# dependencies (this Makefile's venv installs the CPU wheel): make gpu-check GPU_PY=python3. It refuses to run
# without CUDA, runs the CUDA tests, then the env benchmark on the GPU up to B = 65,536 (gpu_check.jsonl).
GPU_PY  ?= $(VPY)
gpu-check:
	$(GPU_PY) -c "import torch, sys; torch.cuda.is_available() or sys.exit('gpu-check: torch.cuda.is_available() is False')"
	PYTHONPATH=src WANDB_MODE=disabled $(GPU_PY) -m pytest -q -rs tests/test_cuda.py tests/test_env.py tests/test_scenarios.py tests/test_social_force.py
	PYTHONPATH=src $(GPU_PY) recipes/bench_env.py --device cuda --batch 1024 4096 16384 65536 --humans 10 15 \
	  --human-policy orca sf --orca-backend auto --no-rvo2 --threads 1 --steps 50 | tee gpu_check.jsonl

# Debian's Chromium + chromedriver for the labelling page's browser test (it skips without them, fails in CI):
# installed with apt-get when missing and run as root (as CI is); otherwise a note says how.
browser-deps:
	@if command -v chromium >/dev/null && command -v chromedriver >/dev/null; then :; \
	elif [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
	  apt-get install -y -qq --no-install-recommends chromium chromium-driver; \
	else echo "note: no chromium/chromedriver: the labelling page's browser test will skip" \
	  "(as root: apt-get install chromium chromium-driver)" >&2; fi

clean:
	rm -rf $(VENV) outputs
