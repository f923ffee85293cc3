#!/usr/bin/env bash
# Runs one phase of the build or the tests and records how long it took:
#   scripts/phase.sh NAME COMMAND [ARGS...]
# With RELPOSE_PHASE_LOG set (.ci/run sets it), appends "NAME<TAB>SECONDS<TAB>EXIT" to that
# file; either way the command's exit code is returned.
set -uo pipefail
name="$1"
shift
start=$(date +%s)
"$@"
rc=$?
if [ -n "${RELPOSE_PHASE_LOG:-}" ]; then
    printf '%s\t%s\t%s\n' "$name" "$(($(date +%s) - start))" "$rc" >> "$RELPOSE_PHASE_LOG"
fi
exit "$rc"
