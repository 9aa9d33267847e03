#!/usr/bin/env bash
# Creates .venv (Python >= 3.11) and installs Valet with the pinned constraints; idempotent and quick
# when nothing changed. Usage: scripts/setup.sh [extra]   (extra: "test" adds the test dependencies)
set -euo pipefail
cd "$(dirname "$0")/.."
extra="${1:-}"
py="${PYTHON:-python3}"

if ! "$py" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  echo "setup: Python >= 3.11 is required (found: $("$py" --version 2>&1))" >&2; exit 1
fi
# Debian's python3 lacks venv/ensurepip until python3-venv is installed; MuJoCo's offscreen
# rendering needs Mesa's EGL. Install both when we can (root with apt), else say what is missing.
need=()
"$py" -c 'import ensurepip, venv' 2>/dev/null || need+=(python3-venv)
ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' || need+=(libegl1 libgl1-mesa-dri)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
  else
    echo "setup: please install: ${need[*]} (apt-get install ${need[*]})" >&2; exit 1
  fi
fi

# The browser test (tests/integration/test_browser_view.py) drives Debian's chromium through
# Playwright; only the test extra wants it, and without it that test skips.
if [ "$extra" = test ] && ! [ -x /usr/bin/chromium ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } ||
      echo "setup: apt-get install chromium failed: the browser test will be skipped" >&2
  else
    echo "setup: no /usr/bin/chromium and not root with apt: the browser test will be skipped (apt-get install chromium)" >&2
  fi
fi

# The PCL comparison tests (tests/unit/test_descriptors_pcl.py) build tests/pcl/pcl_ref.cpp against
# Debian's PCL 1.13: the runtime libraries, g++ and the small header-only packages come from apt here;
# the PCL and FLANN headers are unpacked from their -dev .debs at build time (never installed: libpcl-dev
# pulls ~420 packages, libflann-dev all of HDF5/MPI). Only the test extra wants it, else they skip.
if [ "$extra" = test ]; then
  pcl_pkgs=(libpcl-features1.13 libpcl-filters1.13 libpcl-search1.13 libpcl-kdtree1.13 libpcl-common1.13
    g++ libeigen3-dev libboost-dev)
  pcl_need=()
  for p in "${pcl_pkgs[@]}"; do
    [ "$(dpkg-query -W -f='${db:Status-Abbrev}' "$p" 2>/dev/null)" = "ii " ] || pcl_need+=("$p")
  done
  if [ ${#pcl_need[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
      { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${pcl_need[@]}" >/dev/null; } ||
        echo "setup: apt-get install ${pcl_need[*]} failed: the PCL comparison tests will fail" >&2
    else
      echo "setup: not root with apt: the PCL comparison tests will be skipped (apt-get install ${pcl_need[*]})" >&2
    fi
  fi
fi

[ -x .venv/bin/python ] || "$py" -m venv .venv
stamp=".venv/.valet-setup${extra:+-$extra}"
want="$(cat pyproject.toml constraints.txt | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -c constraints.txt -e ".${extra:+[$extra]}"
  # Compile perception's and the estimator's numba kernels into their caches once (tens of seconds on a
  # fresh checkout), so the first run's services are ready before the simulator's first frame.
  .venv/bin/python -c "from services.perception import descriptors; from services.estimator import kernels; descriptors.warm_up(); kernels.warm_up()" ||
    echo "setup: warming perception's and the estimator's kernels failed: the first frames will wait for the compiler" >&2
  echo "$want" > "$stamp"
fi
