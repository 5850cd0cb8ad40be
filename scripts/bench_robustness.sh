#!/usr/bin/env bash
# The robustness sweep of paper section 5.5 on S2: failure probability, parameter variation
# and dynamic task rate at 0, 0.1, 0.3, 0.5, one factor at a time (add --factorial for every
# combination). Resumable. Extra arguments pass through to `hetuav bench`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
[[ "${HETUAV_NO_SETUP:-0}" == "1" ]] || bash scripts/setup_env.sh
exec .venv/bin/python -m hetuav_ros bench --robustness --instances 50 --out out/robustness "$@"
