# relpose: `make help` lists the targets.
.PHONY: lint-all help setup setup-dev demo test test-rust test-python bench bench-list lint fmt fuzz lock

REL := target/release/relpose
PY := .venv/bin/python
FUZZ_SECONDS ?= 60
PHASE := scripts/phase.sh

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-12s %s\n", $$1, $$2}'

setup: ## .venv with ONNX Runtime + the Python package, and the CLI (target/release/relpose)
	scripts/setup.sh

setup-dev: ## setup plus test, training and baseline dependencies
	scripts/setup.sh dev

demo: setup ## set up, then estimate the relative pose of the bundled image pair
	$(REL) infer data/example/dtu_scan24_000.png data/example/dtu_scan24_010.png

test: setup-dev test-rust test-python ## set up, then run every test (Rust and Python)

test-rust: ## Rust unit, property and CLI end-to-end tests
	$(PHASE) "rust tests" cargo test --workspace --exclude relpose-py --locked --release

test-python: ## pytest suite of the Python package, training and baselines (two workers, a test file each at a time)
	$(PHASE) pytest $(PY) -m pytest -q -n 2 --dist loadfile tests

fuzz: ## every parser and the image decoder under mutated real inputs, FUZZ_SECONDS (60) per target (the test build's package selection, so its artifacts are reused)
	RELPOSE_FUZZ_SECONDS=$(FUZZ_SECONDS) $(PHASE) fuzz cargo test --workspace --exclude relpose-py --test fuzz --locked --release -- --test-threads 2

bench: ## criterion benches of the core (crates/relpose-core/benches), then where the Python ones are
	cargo bench -p relpose-core --locked
	@$(MAKE) --no-print-directory bench-list

bench-list: ## where each bench lives and what it measures (benches/README.md has the numbers)
	@echo "criterion, in the crate (cargo bench -p relpose-core --bench NAME):"
	@for f in crates/relpose-core/benches/*.rs; do \
		printf '  %-40s %s\n' "$$f" "$$(sed -n '/^\/\/!/{s|^//! *||p;q;}' $$f)"; done
	@echo "Python scripts, run on demand (.venv/bin/python benches/NAME.py --help):"
	@for f in benches/*.py; do \
		printf '  %-40s %s\n' "$$f" "$$(sed -n '1s|^""" *||p' $$f)"; done

lint: ## rustfmt, clippy (warnings are errors), ruff (lint and format) and the stub check
	$(PHASE) lint $(MAKE) --no-print-directory lint-all

lint-all:
	cargo fmt --all --check
	cargo clippy --workspace --all-targets --locked --release -- -D warnings
	$(PY) -m ruff check python tests benches docs/results scripts
	$(PY) -m ruff format --check python tests benches docs/results scripts
	$(PY) -m mypy.stubtest relpose._relpose

lock: ## re-resolve the Python locks (requirements/*.lock) from pyproject.toml; UPGRADE=1 for the newest
	scripts/lock.sh

fmt: ## rewrite Rust and Python sources in the house style (rustfmt.toml, pyproject's [tool.ruff])
	cargo fmt --all
	$(PY) -m ruff check --fix python tests benches docs/results scripts
	$(PY) -m ruff format python tests benches docs/results scripts
