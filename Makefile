# navidiff: two commands for a fresh machine, `make demo` and `make test`.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
# torch is pinned in the same pip call as everything else so that no install can pull a CUDA build.
PINS    := torch==2.13.0

.PHONY: venv test demo bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet "$(PINS)" -e ".[dev]"
	touch $(STAMP)

test: $(STAMP)
	WANDB_MODE=disabled $(VPY) -m pytest -q

demo: $(STAMP)
	WANDB_MODE=offline $(VPY) recipes/demo.py

bench: $(STAMP)
	$(VPY) recipes/bench_env.py --batch 1 64 1024 4096 --humans 5 10 15 --human-policy orca sf --threads 1 --steps 100 --device cpu

clean:
	rm -rf $(VENV) outputs
