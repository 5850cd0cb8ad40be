#!/usr/bin/env bash
# The project's test command (README, CI):
#
#   bash scripts/test.sh                 # set up .venv if needed, run the fast tests
#   bash scripts/test.sh -m slow         # any pytest arguments pass through; with -m the
#   bash scripts/test.sh -m ""           #   default marker filter ("not slow") is dropped
#   bash scripts/test.sh tests/test_packaging.py -x
#
# HETUAV_NO_SETUP=1 skips scripts/setup_env.sh (an already-built .venv, no network).
# Exit code: pytest's, except "no tests collected" (5), which is turned into 1.
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."

if [[ "${HETUAV_NO_SETUP:-0}" != "1" ]]; then
    bash scripts/setup_env.sh
fi

marker_args=(-m "not slow")
for arg in "$@"; do
    case "$arg" in
        --) break ;;
        -m | -m*) marker_args=() ;;
    esac
done

echo "[test] .venv/bin/python -m pytest$(printf ' %q' "${marker_args[@]}" "$@")"
set +e
.venv/bin/python -m pytest "${marker_args[@]}" "$@"
rc=$?
set -e

if [[ $rc -eq 5 ]]; then
    echo "[test] ERROR: pytest collected no tests (exit 5); failing, since a run must never pass with no tests" >&2
    exit 1
fi
exit $rc
