#!/usr/bin/env bash
# The main job: bootstrap .venv/ and run the trainer web app on http://127.0.0.1:8000/ with the
# embedded SQLite store (data/col.db). Extra arguments go to `col serve` (e.g. `--port 8001`,
# `--db postgresql+psycopg://...`, `--new-run`, `--no-gusts`).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
cd "$root"
exec "$root/.venv/bin/col" serve "$@"
