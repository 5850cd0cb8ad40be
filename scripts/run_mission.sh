#!/usr/bin/env bash
# The README's main job: a decentralised S2 mission (seed 0): 15 UAV node processes and the
# world simulator over ROS 2 (DDS confined to loopback), each UAV deciding with the
# look-ahead planner (decision-time search on its own model of the world; docs/LOOKAHEAD.md),
# the best decentralised planner measured (docs/BENCHMARKS.md), recorded for Rerun.
#
#   bash scripts/run_mission.sh [extra launch_swarm.py options, e.g. --kill uav_3@5.0,
#                                 or --planner policy for the shipped policy]
#
# Sets up .venv (scripts/setup_env.sh, idempotent), launches the swarm, prints the metrics,
# and writes under out/mission/: schedule.json (validated), metrics.json, mission.rrd
# (open it with: .venv/bin/rerun out/mission/mission.rrd) and gantt.png.
# Exits non-zero when the mission fails. HETUAV_NO_SETUP=1 skips the set-up.
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."

if [[ "${HETUAV_NO_SETUP:-0}" != "1" ]]; then
    bash scripts/setup_env.sh
fi

PY=.venv/bin/python
if [[ ! -x "$PY" ]]; then
    echo "[run_mission] ERROR: $PY not found; run: bash scripts/setup_env.sh" >&2
    exit 2
fi

OUT=out/mission
mkdir -p "$OUT"
.venv/bin/hetuav gen --scenario S2 --seed 0 -o "$OUT/instance.json" >/dev/null
"$PY" scripts/launch_swarm.py "$OUT/instance.json" --seed 0 --planner lookahead \
    --record "$OUT/mission.rrd" -o "$OUT" "$@"
.venv/bin/hetuav show "$OUT/instance.json" "$OUT/schedule.json" --gantt "$OUT/gantt.png" >/dev/null

echo "[run_mission] schedule:    $PWD/$OUT/schedule.json"
echo "[run_mission] recording:   $PWD/$OUT/mission.rrd   (view: .venv/bin/rerun $OUT/mission.rrd)"
echo "[run_mission] Gantt chart: $PWD/$OUT/gantt.png"
