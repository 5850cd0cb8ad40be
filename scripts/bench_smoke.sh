#!/usr/bin/env bash
# The benchmark smoke run (CI): every available planner on the first 10 instances of S1.
# Target: under 10 minutes on a 2-core machine (docs/BENCHMARKS.md). Extra arguments pass
# through to `hetuav bench`, e.g.  bash scripts/bench_smoke.sh --planners greedy ga --jobs 1
# Resumable: run it again after an interruption and only the missing runs are done.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
[[ "${HETUAV_NO_SETUP:-0}" == "1" ]] || bash scripts/setup_env.sh
exec .venv/bin/python -m hetuav_ros bench --scenarios S1 --instances 10 --out out/bench-smoke "$@"
