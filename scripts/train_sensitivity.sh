#!/usr/bin/env bash
# The training side of the sensitivity study of paper section 5.2 (Tables 1, 3, 4), on S1 as the paper.
#
#   bash scripts/train_sensitivity.sh [UPDATES]        # default 3 PPO updates per run
#
# One run per value, each by the same command: from the shipped policy (policies/hetuav_policy.npz,
# trained at the default values), UPDATES PPO updates of >= 2048 decisions on S1 with the paper's
# hyper-parameters (the trainer's defaults: lr 3e-4, clip 0.2, c_H 0.01, 4 epochs, minibatch 64,
# rollback penalty -0.5 decaying to -0.1 with a time constant of 200 updates, eta 10), one value
# changed:
#   PPO clip epsilon (--clip-coef)        0.1, 0.2, 0.5
#   initial CCT penalty (--penalty-start) -0.3, -0.5, -0.8
#   eta of Equation 4 (--eta)             5, 10, 15
# The default values are one run (seed 1), trained three times (seeds 1, 2, 3) to measure the
# spread from the training seed alone; every other value is trained with seeds 1 and 2 (eta with
# seed 1 only: it changes no reward while no training episode leaves a task undone), and each
# run is compared with the default run of its own seed. Then greedy inference of each run's final weights (policy.npz: no
# selection) on the first 50 instances of the S1 test set, under the default simulator.
# The window L is not trained here: the network encodes the newest frame only and its LSTM carries
# every earlier decision (docs/POLICY.md, "The L-frame window"), so L changes no computation of the
# network; scripts/bench_sensitivity.py window measures that at inference.
# Outputs: runs/sens_<run>/ (training), out/sensitivity/<run>.train.log, and
# docs/results/sensitivity/{clip,penalty,eta}.{json,md,png}.
# Runs resume where they stopped (a finished run is skipped; a started one continues from its
# checkpoint; results already in a JSON file are not evaluated again).
set -euo pipefail
cd "$(dirname "$0")/.."
UPDATES="${1:-3}"
[ "${HETUAV_NO_SETUP:-}" = 1 ] || bash scripts/setup_env.sh policy >/dev/null
PY=.venv/bin/python
RES=docs/results/sensitivity
mkdir -p out/sensitivity runs "$RES"
# run name -> the flags that differ from the defaults (the order is the order they run in)
RUNS=(default_s1 default_s2 clip_0.1 clip_0.5 penalty_-0.3 penalty_-0.8 eta_5 eta_15 default_s3
  clip_0.1_s2 clip_0.5_s2 penalty_-0.3_s2 penalty_-0.8_s2)
declare -A FLAGS=([default_s1]="--seed 1" [default_s2]="--seed 2" [default_s3]="--seed 3"
  [clip_0.1]="--seed 1 --clip-coef 0.1" [clip_0.5]="--seed 1 --clip-coef 0.5"
  [penalty_-0.3]="--seed 1 --penalty-start -0.3" [penalty_-0.8]="--seed 1 --penalty-start -0.8"
  [eta_5]="--seed 1 --eta 5" [eta_15]="--seed 1 --eta 15"
  [clip_0.1_s2]="--seed 2 --clip-coef 0.1" [clip_0.5_s2]="--seed 2 --clip-coef 0.5"
  [penalty_-0.3_s2]="--seed 2 --penalty-start -0.3" [penalty_-0.8_s2]="--seed 2 --penalty-start -0.8")
for r in "${RUNS[@]}"; do
  run="runs/sens_${r}"
  [ -f "$run/done" ] && continue
  resume=()
  [ -f "$run/checkpoint.npz" ] && resume=(--resume "$run/checkpoint.npz")
  # shellcheck disable=SC2086
  $PY scripts/train.py --exp-name "sens_${r}" --scenarios S1 --init-from policies/hetuav_policy.npz \
    --total-steps $((UPDATES * 2048)) --eval-every 0 --save-every 1 --num-workers 0 --no-progress \
    ${FLAGS[$r]} "${resume[@]}" >> "out/sensitivity/${r}.train.log" 2>&1
  touch "$run/done"
  tail -1 "out/sensitivity/${r}.train.log"
done
evaluate() {  # PARAM LABEL REFERENCE VALUE=RUN ...: one table and plot per parameter
  local param="$1" label="$2" ref="$3"; shift 3
  local args=("--run=${ref}=runs/sens_default_s1/policy.npz" "--run=${ref}=runs/sens_default_s2/policy.npz"
    "--run=${ref}=runs/sens_default_s3/policy.npz")
  for vr in "$@"; do args+=("--run=${vr%%=*}=runs/sens_${vr#*=}/policy.npz"); done
  $PY scripts/bench_sensitivity.py trained --param "$param" --label "$label" --reference "$ref" --scenario S1 \
    --instances 50 "${args[@]}" --out "$RES/$param" > "out/sensitivity/${param}.log" 2>&1
  cat "$RES/$param.md"
}
evaluate clip "PPO clip epsilon" 0.2 0.1=clip_0.1 0.5=clip_0.5 0.1=clip_0.1_s2 0.5=clip_0.5_s2
evaluate penalty "initial CCT penalty" -0.5 -0.3=penalty_-0.3 -0.8=penalty_-0.8 -0.3=penalty_-0.3_s2 -0.8=penalty_-0.8_s2
evaluate eta "eta (Equation 4)" 10 5=eta_5 15=eta_15
