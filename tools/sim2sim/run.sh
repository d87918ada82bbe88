#!/usr/bin/env bash
# Runs the MuJoCo sim-to-sim checker in its own virtual environment.
#
#   tools/sim2sim/run.sh --card runs/walk/<stamp>/policy.json [--compare runs/walk/<stamp>/eval.json] [...]
#   tools/sim2sim/run.sh --self-test        # the unit tests (also installs requirements-test.txt)
#
# The venv lives in ${SIM2SIM_VENV:-target/sim2sim-venv} (a relative path is taken from the
# repository root); it is created on first use with ${SIM2SIM_PYTHON:-python3} and re-synced
# whenever a requirements file changes. Relative paths in the arguments are taken from the
# directory this script was called from.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="${SIM2SIM_VENV:-target/sim2sim-venv}"
case "$venv" in /*) ;; *) venv="$root/$venv" ;; esac

req="$here/requirements.txt"
if [[ "${1:-}" == "--self-test" ]]; then
    req="$here/requirements-test.txt"
fi

if [[ ! -x "$venv/bin/python" ]]; then
    "${SIM2SIM_PYTHON:-python3}" -m venv "$venv"
fi
# pip runs only when the requirements differ from what this venv was last synced with
stamp="$venv/.sim2sim-$(basename "$req" .txt)"
want="$(cat "$req" "$here/requirements.txt")"
if [[ ! -f "$stamp" || "$(cat "$stamp")" != "$want" ]]; then
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req"
    printf '%s' "$want" > "$stamp"
fi

if [[ "${1:-}" == "--self-test" ]]; then
    shift
    cd "$here"
    exec "$venv/bin/python" -m unittest -v test_sim2sim "$@"
fi
exec "$venv/bin/python" "$here/sim2sim.py" "$@"
