# Two entry points, each creating or reusing .venv by itself:
#   make reproduce   the main job
#   make test        the default test suite, on every core (pytest-xdist, a module per
#                    worker, handed out heaviest first: tests/conftest.py's HEAVY_FIRST;
#                    9.9 min from a fresh clone on 2 cores, venv included, 2026-12-25)
#   make docs        the documentation site (mkdocs) into build/site/, after running its
#                    examples (tests/test_docs.py)
#   make media       the README's rollout GIFs (docs/results/media/e{1,2,3}.gif, seed 0, full
#                    horizons); CONTROLLERS=rl,es-drl,NAME puts NAME beside them (with
#                    three panels pass MEDIA_W=224 MEDIA_H=168: E2 then measured 1.6 MB)
#
# The venv gets the exact versions of constraints.txt (pyproject.toml holds the ranges esdrl
# works with), so these commands reproduce bit for bit; a change of either file reinstalls.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
CONSTRAINTS := constraints.txt
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml $(CONSTRAINTS) | cksum | cut -d' ' -f1)
export MUJOCO_GL ?= egl

$(STAMP): pyproject.toml $(CONSTRAINTS)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c $(CONSTRAINTS) -e '.[dev]'
	touch $(STAMP)

.PHONY: install reproduce test test-all lint bench media docs
install: $(STAMP)

reproduce: $(STAMP)
	$(BIN)/esdrl reproduce $(if $(FULL),,--quick) --out $(or $(OUT),results)

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy src
	$(BIN)/pytest -q -n auto --dist loadscope --no-loadscope-reorder

test-all: $(STAMP)
	$(BIN)/pytest -q -n auto --dist loadscope --no-loadscope-reorder -m ''

bench: $(STAMP)
	$(BIN)/pip install -q -c $(CONSTRAINTS) -e '.[dev,bench]'
	$(BIN)/python benchmarks/env_step.py

docs: $(STAMP)
	$(BIN)/pip install -q -c $(CONSTRAINTS) -e '.[dev,docs]'
	$(BIN)/pytest -q tests/test_docs.py
	$(BIN)/mkdocs build --strict

CONTROLLERS ?= rl,es-drl
MEDIA_W ?= 256
MEDIA_H ?= 192
media: $(STAMP)
	$(BIN)/esdrl rollout E1 --controller $(CONTROLLERS) --every 4 --fps 10 --width $(MEDIA_W) --height $(MEDIA_H) --force --video docs/results/media/e1.gif
	$(BIN)/esdrl rollout E2 --controller $(CONTROLLERS) --every 6 --fps 10 --width $(MEDIA_W) --height $(MEDIA_H) --force --video docs/results/media/e2.gif
	$(BIN)/esdrl rollout E3 --controller $(CONTROLLERS) --every 20 --fps 10 --width $(MEDIA_W) --height $(MEDIA_H) --force --video docs/results/media/e3.gif
