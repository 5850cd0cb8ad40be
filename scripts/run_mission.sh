#!/usr/bin/env bash
# The README's main job: one mission of the greedy baseline on scenario S2 (seed 0).
#
#   bash scripts/run_mission.sh
#
# Sets up .venv (scripts/setup_env.sh, idempotent), runs one simulated episode, checks the
# schedule with the validator (hetuav simulate exits 1 on an invalid one and writes
# nothing) and writes the schedule and its Gantt chart under out/mission/, next to the
# instance file it was run on (the same instance: the generator is seeded).
# HETUAV_NO_SETUP=1 skips the set-up (an already-built .venv, no network).
# (This becomes the ROS 2 swarm launch once the nodes exist.)
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."

if [[ "${HETUAV_NO_SETUP:-0}" != "1" && -f scripts/setup_env.sh ]]; then
    bash scripts/setup_env.sh
fi

HETUAV=.venv/bin/hetuav
if [[ ! -x "$HETUAV" ]]; then
    echo "[run_mission] ERROR: $HETUAV not found; run: bash scripts/setup_env.sh" >&2
    exit 2
fi

OUT=out/mission
"$HETUAV" gen --scenario S2 --seed 0 -o "$OUT/instance.json"
"$HETUAV" simulate --scenario S2 --seed 0 --planner greedy -o "$OUT/schedule.json" --gantt "$OUT/gantt.png"

echo "[run_mission] instance:    $PWD/$OUT/instance.json"
echo "[run_mission] schedule:    $PWD/$OUT/schedule.json"
echo "[run_mission] Gantt chart: $PWD/$OUT/gantt.png"
echo "[run_mission] inspect:     $HETUAV show $OUT/instance.json $OUT/schedule.json"
