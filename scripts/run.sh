#!/usr/bin/env bash
# The main job: bootstrap .venv/ and run col. Until the web app lands this flies the quadrotor
# landing task with the scripted pilot and prints each episode's outcome. Extra arguments go
# to `col fly` (e.g. `--pilot human --episodes 20`).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
cd "$root"
exec "$root/.venv/bin/col" fly "$@"
