#!/usr/bin/env bash
# The full benchmark sweep: every available planner on the 4 x 50 test-set instances.
# A longer job (hours on 2 cores); resumable: run it again after an interruption and only the
# missing runs are done. Extra arguments pass through to `hetuav bench`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
[[ "${HETUAV_NO_SETUP:-0}" == "1" ]] || bash scripts/setup_env.sh
exec .venv/bin/python -m hetuav_ros bench --scenarios S1 S2 S3 S4 --instances 50 --out out/bench-full "$@"
