#!/usr/bin/env bash
# Refreshes the Python locks on purpose (`make lock`; `make lock UPGRADE=1` takes the newest
# versions pyproject.toml allows, else the current pins are kept where they still fit):
#   requirements/dev.lock      every extra (test, train, baselines, distributed) + tools.in
#   requirements/runtime.lock  the base install + tools.in, at the dev lock's versions
# Exact versions with hashes, for CPython 3.11 on x86_64 Linux (the machines this project runs
# on). Resolved with uv, installed into a temporary folder; prints what changed.
set -euo pipefail
cd "$(dirname "$0")/.."
uv_version=0.13.15
tool="$(mktemp -d)"
trap 'rm -rf "$tool"' EXIT
python3 -m pip install --disable-pip-version-check --root-user-action=ignore -q --target "$tool" "uv==$uv_version"
pins() { grep -hE '^[A-Za-z0-9]' "$@" 2>/dev/null | sed 's/ .*//' | sort -u; }
pins requirements/dev.lock requirements/runtime.lock > "$tool/before"
upgrade=()
[ "${UPGRADE:-0}" = 1 ] && upgrade=(--upgrade)
compile() {
    PYTHONPATH="$tool" "$tool/bin/uv" pip compile --quiet --generate-hashes \
        --python-version 3.11 --python-platform x86_64-manylinux_2_28 "${upgrade[@]}" "$@"
}
compile pyproject.toml requirements/tools.in --all-extras -o requirements/dev.lock
compile pyproject.toml requirements/tools.in -c requirements/dev.lock -o requirements/runtime.lock
pins requirements/dev.lock requirements/runtime.lock > "$tool/after"
if cmp -s "$tool/before" "$tool/after"; then
    echo "locks unchanged"
else
    echo "lock changes (- before, + after):"
    { diff "$tool/before" "$tool/after" || true; } | grep '^[<>]' | sed 's/^</  -/; s/^>/  +/'
fi
