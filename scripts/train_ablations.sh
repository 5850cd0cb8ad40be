#!/usr/bin/env bash
# The ablations of paper section 5.4, trained by one recipe and compared on the S1-S3 test sets.
#
#   bash scripts/train_ablations.sh [ROUNDS]          # default 10 imitation rounds per variant
#
# Each variant (full, w/o LSTM, w/o attention, w/o CCT) is trained from scratch by the same
# command: ROUNDS rounds of imitation of GA plans (ga:n_gen=10) followed under the online
# rules, 2048 decisions per round, one PPO update, seed 1, scenario mix S1,S2,S3; the teacher's
# plans are cached in runs/abl_plans so every variant imitates the very same episodes and
# only the first pays for GA. Then greedy inference on the first 50 instances of the S1, S2
# and S3 test sets (w/o CCT: with CCT off in the simulator, as it was trained).
# Outputs: runs/abl_<variant>/ (training), out/ablations/<variant>.json and .log (results).
# Runs resume where they stopped (a finished variant is skipped).
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS="${1:-10}"
[ "${HETUAV_NO_SETUP:-}" = 1 ] || bash scripts/setup_env.sh >/dev/null
PY=.venv/bin/python
mkdir -p out/ablations runs
declare -A FLAGS=([full]="" [no_lstm]="--no-use-lstm" [no_attention]="--no-use-attention" [no_cct]="--no-cct")
for v in full no_lstm no_attention no_cct; do
  run="runs/abl_${v}"
  if [ ! -f "$run/best.npz" ] || [ ! -f "out/ablations/${v}.json" ]; then
    resume=()
    [ -f "$run/checkpoint.npz" ] && resume=(--resume "$run/checkpoint.npz")
    if [ ! -f "$run/best.npz" ] || [ ${#resume[@]} -gt 0 ]; then
      # shellcheck disable=SC2086
      $PY scripts/train.py --exp-name "abl_${v}" --scenarios S1,S2,S3 --bc-teacher "online:cache=runs/abl_plans:ga:n_gen=10" \
        --bc-updates "$ROUNDS" --total-steps 2048 --eval-every "$ROUNDS" --save-every 1 --num-workers 2 \
        --no-progress ${FLAGS[$v]} "${resume[@]}" 2>&1 | tee "out/ablations/${v}.train.log" | grep -v Warn
    fi
    $PY scripts/bench_policy.py --policy "$run/best.npz" --instances 50 --strategies greedy --scenarios S1,S2,S3 \
      --json "out/ablations/${v}.json" > "out/ablations/${v}.log" 2>&1
    tail -5 "out/ablations/${v}.log"
  fi
done
