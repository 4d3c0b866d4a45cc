#!/usr/bin/env bash
# Bootstrap .venv/ and run the default test suite; the whole set-up on a fresh machine.
# The browser tests drive Debian's chromium (Playwright, executable_path=/usr/bin/chromium; no
# downloaded browser) and the store tests start a throwaway PostgreSQL cluster with Debian's
# postgresql package (tests/pg.py; no service is used). Both are installed here when missing and
# this user may (root, or sudo without a password); otherwise it says what to install and goes on,
# and those tests fail with the same message. COL_TEST_PG_URL names an existing server instead.
# Fails when no test ran (pytest's exit 5).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
cd "$root"
export PYTHONUNBUFFERED=1

need=()
[ -x /usr/bin/chromium ] || need+=(chromium)
if [ -z "${COL_TEST_PG_URL:-}" ] && ! compgen -G "/usr/lib/postgresql/*/bin/initdb" >/dev/null \
   && ! command -v initdb >/dev/null; then
  need+=(postgresql)
fi
if [ "${#need[@]}" -gt 0 ]; then
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null && sudo -n true 2>/dev/null; then SUDO="sudo -n"; else SUDO="none"; fi
  fi
  if [ "$SUDO" = "none" ] || ! command -v apt-get >/dev/null; then
    echo "scripts/test.sh: the browser / PostgreSQL tests need Debian's ${need[*]}:" \
         "run 'apt-get install -y ${need[*]}' as root (they will fail until then)" >&2
  else
    echo "[test] installing Debian's ${need[*]} (once)" >&2
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get install -y --no-install-recommends "${need[@]}" >/dev/null 2>&1 || {
      $SUDO apt-get update >/dev/null && $SUDO apt-get install -y --no-install-recommends "${need[@]}" >/dev/null; }
  fi
fi

set +e
"$root/.venv/bin/python" -m pytest "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "scripts/test.sh: pytest collected no tests; that is a failure" >&2
  exit 1
fi
exit "$rc"
