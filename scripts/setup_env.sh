#!/usr/bin/env bash
# Idempotent set-up of the project's virtual environment (.venv at the repo root).
#
#   bash scripts/setup_env.sh            # the default requirement sets (REQUIREMENTS below)
#   bash scripts/setup_env.sh ros torch  # plus requirements/ros.txt and requirements/torch.txt
#   HETUAV_EXTRA_REQS="ros" bash scripts/setup_env.sh   # same, from the environment
#
# Creates .venv if missing (python3 -m venv), upgrades pip only if it is older than
# PIP_MIN, installs the pinned requirements and the package itself in editable mode.
# A stamp in .venv holds a hash of the requirement files and build files; when nothing
# changed (and the package still imports from this checkout) it installs nothing.
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$PWD
VENV=${HETUAV_VENV:-$ROOT/.venv}
PYTHON=${PYTHON:-python3}
PIP_MIN=23.0
STAMP=$VENV/.hetuav-setup-stamp

# Requirement sets installed by default: one name per line, each requirements/<name>.txt
# (an exact pip freeze, made from requirements/<name>.in).
REQUIREMENTS=(
    core
    baselines
    viz
    ros
    zenoh
    policy
)

log() { echo "[setup_env] $*"; }

# Extra sets from the arguments and HETUAV_EXTRA_REQS (space separated).
read -r -a env_extra <<<"${HETUAV_EXTRA_REQS:-}"
for name in "$@" "${env_extra[@]}"; do
    [[ -n "$name" ]] || continue
    [[ " ${REQUIREMENTS[*]} " == *" $name "* ]] || REQUIREMENTS+=("$name")
done
REQ_FILES=()
for name in "${REQUIREMENTS[@]}"; do
    f=requirements/$name.txt
    if [[ ! -f "$f" ]]; then
        echo "[setup_env] ERROR: no requirement file $f" >&2
        exit 2
    fi
    REQ_FILES+=("$f")
done

# Two set-ups at once (parallel test runs) must not interleave pip installs.
if command -v flock >/dev/null 2>&1; then
    exec 9<"$ROOT/scripts/setup_env.sh"
    flock 9
fi

export PIP_NO_INPUT=1 PIP_DISABLE_PIP_VERSION_CHECK=1
if [[ "${CI:-}" == "true" ]]; then
    export PIP_PROGRESS_BAR=off
fi

# 1. The venv: create it if missing or broken.
if [[ -x "$VENV/bin/python" ]] && "$VENV/bin/python" -c 'import sys' >/dev/null 2>&1; then
    :
else
    if [[ -e "$VENV" ]]; then
        log "existing $VENV is broken: removing it"
        rm -rf "$VENV"
    fi
    log "creating $VENV with $("$PYTHON" --version 2>&1) ($(command -v "$PYTHON"))"
    "$PYTHON" -m venv "$VENV"
fi
VPY=$VENV/bin/python

# 2. Hash of everything that decides what gets installed.
stamp_hash() {
    {
        for f in "${REQ_FILES[@]}" setup.py setup.cfg pyproject.toml; do
            echo "== $f"
            [[ -f "$f" ]] && cat "$f"
        done
        echo "== python"
        "$VPY" -c 'import sys; print(sys.version)'
    } | sha256sum | cut -d' ' -f1
}
want=$(stamp_hash)

# The editable install must still import from this checkout (not from a moved copy).
package_ok() {
    (cd / && "$VPY" - "$ROOT" <<'PY'
import os, sys
import hetuav_ros
root = os.path.realpath(sys.argv[1])
sys.exit(0 if os.path.realpath(hetuav_ros.__file__).startswith(root + os.sep) else 1)
PY
    ) >/dev/null 2>&1
}

if [[ -f "$STAMP" && "$(cat "$STAMP")" == "$want" ]] && package_ok; then
    log "up to date ($VENV, ${REQ_FILES[*]}): nothing to install"
    exit 0
fi

# 3. pip, only if too old.
if ! "$VPY" - "$PIP_MIN" <<'PY'
import sys
from importlib.metadata import version
def key(v):
    return tuple(int(p) if p.isdigit() else 0 for p in v.split(".")[:3])
sys.exit(0 if key(version("pip")) >= key(sys.argv[1]) else 1)
PY
then
    log "upgrading pip (need >= $PIP_MIN)"
    "$VPY" -m pip install --upgrade "pip>=$PIP_MIN"
fi

# 4. Pinned requirements, all in one resolver run.
req_args=()
for f in "${REQ_FILES[@]}"; do req_args+=(-r "$f"); done
log "installing ${REQ_FILES[*]}"
"$VPY" -m pip install "${req_args[@]}"

# 5. The package itself, editable, without touching the pinned dependencies.
log "installing hetuav_ros in editable mode"
"$VPY" -m pip install --no-deps -e .

if ! "$VPY" -m pip check; then
    log "WARNING: pip check reports inconsistent dependencies (see above)"
fi

echo "$want" >"$STAMP.tmp"
mv "$STAMP.tmp" "$STAMP"
log "done: $VENV"
