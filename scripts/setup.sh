#!/usr/bin/env bash
# Sets up relpose from a fresh clone: the Python environment in .venv (with ONNX Runtime,
# whose shared library the Rust code loads), the Python package (Rust extension built in
# release mode) and the CLI at target/release/relpose.
#   scripts/setup.sh        runtime only (what `relpose infer` needs): requirements/runtime.lock
#   scripts/setup.sh dev    plus test, training and baseline dependencies: requirements/dev.lock
# Every Python package comes from the committed lock, with exact versions and hashes, installed
# without dependency resolution (`make lock` refreshes the locks on purpose).
set -euo pipefail
cd "$(dirname "$0")/.."
mode="${1:-runtime}"
python="${PYTHON:-python3}"
case "$mode" in
    runtime) lock=requirements/runtime.lock ;;
    dev) lock=requirements/dev.lock ;;
    *) echo "scripts/setup.sh: unknown mode '$mode' (expected 'runtime' or 'dev')" >&2; exit 2 ;;
esac
if [ ! -x .venv/bin/python ]; then
    "$python" -m venv .venv
fi
export VIRTUAL_ENV="$PWD/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
phase=scripts/phase.sh
$phase "python setup" .venv/bin/python -m pip install --disable-pip-version-check \
    --root-user-action=ignore -q --require-hashes --no-deps --only-binary :all: -r "$lock"
# One cargo feature set for the CLI, the extension and the tests (relpose-core's Cargo.toml), so
# maturin reuses the core that cargo just built.
$phase "rust build" cargo build --release --locked -p relpose-cli
$phase "python ext" .venv/bin/maturin develop --release --locked -q
