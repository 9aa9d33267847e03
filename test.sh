#!/usr/bin/env bash
# Quick start 2: set up with the test dependencies, then run the default test suite
# (unit + multi-process integration; `-m slow` runs the long ones). Extra arguments go to pytest.
#
# Without a test path among the arguments, the unit tests run on two pytest-xdist workers (one process
# each, no network: they gain almost 2x on 2 cores), then the integration tests run one at a time (each
# starts its own processes and would contend with a second). With a path (`./test.sh tests/unit/test_rl.py`,
# `...::test_name`), pytest runs once, serially, on what was named.
set -euo pipefail
cd "$(dirname "$0")"
scripts/setup.sh test
named=0
for a in "$@"; do
  case "$a" in
    -*) ;;
    *::* | tests | tests/*) named=1 ;;
    *) [ -e "$a" ] && named=1 ;;
  esac
done
run() {
  set +e
  .venv/bin/python -m pytest "$@"
  local rc=$?
  set -e
  return "$rc"
}
if [ "$named" = 1 ]; then
  rc=0; run "$@" || rc=$?
  if [ "$rc" = 5 ]; then echo "test.sh: pytest collected no tests: failing" >&2; exit 1; fi
  exit "$rc"
fi
unit=0; run tests/unit -n 2 --dist loadfile "$@" || unit=$?
integ=0; run tests/integration "$@" || integ=$?
if [ "$unit" = 5 ] && [ "$integ" = 5 ]; then echo "test.sh: pytest collected no tests: failing" >&2; exit 1; fi
for rc in "$unit" "$integ"; do
  if [ "$rc" != 0 ] && [ "$rc" != 5 ]; then exit "$rc"; fi
done
exit 0
