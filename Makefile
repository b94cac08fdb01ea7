# skip-cli: `make check` installs what the tests need and runs every check CI runs.
PYTHON ?= python3
PY_DIRS := python tests benchmarks fixtures examples
# torch from PyPI is a multi-GB CUDA build: one exact version, installed before the extras.
TORCH ?= torch==2.15.0
EXTRAS ?= cli,lerobot,mcap,view,train,bench,cluster,dev

.PHONY: help dev check lint-rust test-rust lint-python test-python bench

help:  ## List the targets.
	@grep -E '^[a-z-]+:.*##' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

dev:  ## Build the extension (release) and install the package with every extra the tests use.
	$(PYTHON) -m pip install -q --upgrade pip
	$(PYTHON) -m pip install -q '$(TORCH)'
	$(PYTHON) -m pip install -q -e '.[$(EXTRAS)]'

lint-rust:  ## rustfmt and clippy (pedantic, warnings are errors) on both crates.
	cargo fmt --all --check
	cargo clippy --workspace --all-targets -- -D warnings

test-rust:  ## The core's unit, doc, golden-free and property tests (no Python linked).
	cargo test -p msk-core

lint-python:  ## ruff, mypy (strict) and stubtest of the extension's .pyi.
	$(PYTHON) -m ruff check $(PY_DIRS)
	$(PYTHON) -m ruff format --check $(PY_DIRS)
	$(PYTHON) -m mypy
	$(PYTHON) -m mypy.stubtest skip_cli._msk

test-python:  ## pytest: golden vectors, real data, API, CLI.
	$(PYTHON) -m pytest

check: dev lint-rust test-rust lint-python test-python  ## Everything, from a fresh clone.

bench:  ## The speed benchmarks (not tests; they print ratios against baselines).
	cargo bench -p msk-core
	$(PYTHON) benchmarks/bench_core.py
	$(PYTHON) benchmarks/bench_annotate.py
	$(PYTHON) benchmarks/bench_train.py
