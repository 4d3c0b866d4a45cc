#!/usr/bin/env bash
# Create or reuse .venv/ at the repository root and install col into it (idempotent).
# torch 2.13.0 goes in first: a looser pin would pull a multi-GB CUDA build. If a torch is
# already installed in .venv (e.g. your own GPU build), it is kept.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
venv="$root/.venv"
py="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
  echo "[bootstrap] creating $venv" >&2
  "$py" -m venv "$venv"
fi
vpy="$venv/bin/python"
"$vpy" -c 'import sys; assert sys.version_info >= (3, 11), "col needs Python >= 3.11"'

if ! "$vpy" -c 'import torch' >/dev/null 2>&1; then
  echo "[bootstrap] installing torch==2.13.0 (CPU build)" >&2
  "$vpy" -m pip install --quiet --upgrade pip
  "$vpy" -m pip install --quiet "torch==2.13.0"
fi

# Reinstall the project only when its metadata changed (or was never installed).
stamp="$venv/.col-install-stamp"
want="$(cat pyproject.toml | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ] || ! "$vpy" -c 'import col_core, app' >/dev/null 2>&1; then
  echo "[bootstrap] installing col and its dependencies" >&2
  "$vpy" -m pip install --quiet -e ".[dev,export,attack,tls,ray]"  # ray: col bench learn --ray, col sweep
  # d3rlpy (the outside user of an export in tests/component/test_export.py) pins gymnasium==1.0.0
  # and the old gym; it runs on our gymnasium, so it goes in without its pins (gym 0.26 beside it).
  "$vpy" -m pip install --quiet --no-deps "d3rlpy==2.8.1" "gym==0.26.2"
  "$vpy" -m pip install --quiet structlog colorama dataclasses-json scikit-learn cloudpickle gym-notices h5py
  # (the browser tests use Debian's chromium, installed by .ci/run or `apt-get install -y chromium`)
  echo "$want" > "$stamp"
fi
