# Every target reuses the same set-up step, so each command works on its own on a fresh machine.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
ALGO ?=
ARGS ?=
# RUN=<run dir> names an existing run on every target (train resumes it); RESUME= is 0.1.0's
# spelling for train, kept until 0.3.0.
RUN ?=
RESUME ?=

.PHONY: setup test bench train eval compare study show clean

setup: $(STAMP)

# CPU torch first (plain `torch` would pull a multi-GB CUDA build), then the project, then
# imitation with --no-deps: 1.0.1 pins gymnasium~=0.29 and stable-baselines3~=2.2, yet its DAgger
# and BC run with ours (gymnasium 1.x, SB3 2.9.2; docs/outside.md), and the examples extra holds
# what their imports need.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev,ray,examples]"
	$(PY) -m pip install -q --no-deps imitation==1.0.1
	touch $(STAMP)

# Two pytest workers (most tests wait on spawned processes), then the deadline tests alone;
# exit status 5 is "no test selected" (a PYTEST_ARGS subset without serial tests).
# A subset: a folder per package (tests/envs, tests/collectors, tests/losses, tests/pipeline,
# tests/faults) or a file, e.g. make test PYTEST_ARGS="tests/losses/test_networks.py -k nav".
TEST_WORKERS ?= 2
test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) -m "not serial" $(PYTEST_ARGS)
	$(PY) -m pytest -q -p no:xdist -m serial $(PYTEST_ARGS) || test $$? -eq 5

bench: $(STAMP)
	@set -e; for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b; done

train: $(STAMP)
	$(PY) -m pipeline train $(if $(ALGO),--algo $(ALGO)) $(if $(RUN),RUN=$(RUN)) $(if $(RESUME),--resume $(RESUME)) $(ARGS)

# Held-out metrics (with 95 % intervals) of a trained run: make eval RUN=runs/<dir> ARGS="episodes=3"
eval: $(STAMP)
	$(PY) -m pipeline eval RUN=$(RUN) $(ARGS)

# The variants of a study, each on every seed, MINUTES per run (default 10), final evaluation on
# a large held-out suite: make compare MINUTES=10 SEEDS=0,1,2 ALGOS=mindagger,dagger [STUDY=rl|target]
# (FAMILY= is STUDY='s old name: taken with a notice until 0.3.0)
MINUTES ?= 10
SEEDS ?= 0
STUDY ?= imitation
FAMILY ?=
ALGOS ?=
compare: $(STAMP)
	$(PY) -m pipeline compare $(if $(RUN),RUN=$(RUN)) minutes=$(MINUTES) seeds=$(SEEDS) $(if $(FAMILY),family=$(FAMILY),study=$(STUDY)) $(if $(ALGOS),algos=$(ALGOS)) $(ARGS)

# A paper's table under its own protocol and ours, from one command that resumes:
# make study NAME=seed000-static [ARGS="protocols=ours variants=mindagger,dagger seeds=0,1"]
# (records and page in docs/results/, runs under runs/studies/; docs/results/README.md)
NAME ?=
study: $(STAMP)
	$(PY) -m pipeline study $(NAME) $(ARGS)

show: $(STAMP)
	$(PY) -m envs.show $(LAYOUT)

clean:
	rm -rf $(VENV) build *.egg-info
