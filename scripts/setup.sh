#!/usr/bin/env bash
# Sets up a fresh Debian machine for Tendril: the CPU Vulkan driver (lavapipe)
# when no Vulkan device exists, and a virtual environment at .venv with the
# project installed. Safe to run twice: every step checks before it acts.
set -euo pipefail
cd "$(dirname "$0")/.."

need_vulkan_driver() {
  # lavapipe must be Mesa >= 24.3 (SAPIEN needs VK_KHR_external_semaphore_fd).
  [ -f /usr/share/vulkan/icd.d/lvp_icd.json ] || return 0
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null | sed -E 's/^[0-9]+://; s/[^0-9.].*//')
  [ -n "$v" ] || return 1  # driver present but not from dpkg: trust it
  dpkg --compare-versions "$v" lt 24.3
}

install_vulkan_driver() {
  local sudo=""
  [ "$(id -u)" = 0 ] || sudo="sudo"
  if grep -q '^12' /etc/debian_version 2>/dev/null; then
    if [ ! -f /etc/apt/sources.list.d/backports.sources ] && [ -f /etc/apt/sources.list.d/debian.sources ]; then
      awk 'BEGIN{RS="";ORS="\n\n"} /Suites: bookworm( |$)/{sub(/Suites:[^\n]*/,"Suites: bookworm-backports"); print; exit}' \
        /etc/apt/sources.list.d/debian.sources | $sudo tee /etc/apt/sources.list.d/backports.sources >/dev/null
    fi
    $sudo apt-get update -qq
    $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
  else
    $sudo apt-get update -qq
    $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
  fi
}

if command -v apt-get >/dev/null && [ "${TENDRIL_SKIP_VULKAN:-0}" != 1 ] && need_vulkan_driver; then
  echo "setup: installing the CPU Vulkan driver (Mesa lavapipe)"
  install_vulkan_driver
fi

# The browser test drives Debian's Chromium (a test tool's own browser download fails offline).
if [ "${1:-}" = "--tests" ] && [ ! -x /usr/bin/chromium ] && command -v apt-get >/dev/null; then
  echo "setup: installing Chromium for the browser test"
  sudo=""; [ "$(id -u)" = 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
fi

# The durability test counts the gateway's fdatasync calls with strace.
if [ "${1:-}" = "--tests" ] && ! command -v strace >/dev/null && command -v apt-get >/dev/null; then
  echo "setup: installing strace for the durability test"
  sudo=""; [ "$(id -u)" = 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq strace >/dev/null
fi

# The registry tests run on a real PostgreSQL server too (tests/helpers/postgres.py runs initdb and pg_ctl).
if [ "${1:-}" = "--tests" ] && ! ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1 && ! command -v pg_ctl >/dev/null \
    && command -v apt-get >/dev/null; then
  echo "setup: installing PostgreSQL for the registry tests"
  sudo=""; [ "$(id -u)" = 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
# The tests also need the deep-RL baseline's torch (CPU build: where no local wheel of it is at hand,
# PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu keeps pip from taking the CUDA one).
extras=test
[ "${1:-}" = "--tests" ] && extras=test,baseline
stamp=.venv/.tendril-installed-${extras/,/-}
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "setup: installing the project into .venv ($extras)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[$extras]"
  # sapien pulls the GUI build of OpenCV, which shares the cv2 folder with the
  # headless build: remove it, then reinstall the headless build over the gap.
  if .venv/bin/python -m pip show -q opencv-python >/dev/null 2>&1; then
    headless=$(.venv/bin/python -c "import importlib.metadata as m; print(m.version('opencv-python-headless'))")
    .venv/bin/python -m pip uninstall -q -y opencv-python
    .venv/bin/python -m pip install -q --force-reinstall --no-deps "opencv-python-headless==$headless"
  fi
  .venv/bin/python -c "import cv2, sapien, zenoh" || { echo "setup: the installed packages do not import" >&2; exit 1; }
  touch "$stamp"
fi
