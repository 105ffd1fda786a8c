#!/usr/bin/env bash
# Set up a fresh Debian bookworm machine (as root) for spatialactor: the Vulkan software driver
# SAPIEN needs, a virtual environment in .venv with pinned dependencies, and the core plus the
# three plugin distributions in editable mode. Idempotent: a second run checks and changes nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
log() { printf '[setup] %s\n' "$*"; }

# --- 1. Vulkan driver ----------------------------------------------------------------------
have_vulkan_device() {
  # A GPU box ships its own ICD; a machine set up before has Mesa >= 25 from backports.
  ls /usr/share/vulkan/icd.d/nvidia_icd*.json /etc/vulkan/icd.d/nvidia_icd*.json >/dev/null 2>&1 && return 0
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
  [[ -n "$v" ]] && dpkg --compare-versions "$v" ge 25 && return 0
  return 1
}

if [[ "${SPATIALACTOR_SKIP_APT:-0}" != 1 ]] && ! have_vulkan_device; then
  if [[ $(id -u) -ne 0 ]]; then
    log "no Vulkan device and not root: install Mesa >= 25 (lavapipe) yourself, or re-run as root" >&2
    exit 1
  fi
  src=/etc/apt/sources.list.d/debian.sources
  bp=/etc/apt/sources.list.d/spatialactor-backports.sources
  if [[ ! -f "$bp" ]]; then
    uris=$(awk '/^URIs:/ {print $2; exit}' "$src")
    if [[ -z "$uris" ]]; then
      log "cannot read the Debian mirror URI from $src" >&2; exit 1
    fi
    log "adding the bookworm-backports suite from $src"
    printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
      "$uris" > "$bp"
  fi
  log "installing Mesa's Vulkan software driver from bookworm-backports"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports \
    mesa-vulkan-drivers libvulkan1 >/dev/null
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq ffmpeg >/dev/null || true
fi

# --- 2. Python environment -------------------------------------------------------------------
PY=${PYTHON:-python3}
if [[ ! -x .venv/bin/python ]]; then
  log "creating .venv"
  "$PY" -m venv .venv
fi
stamp=.venv/.spatialactor-stamp
want=$(cat requirements/pins.txt pyproject.toml plugins/*/pyproject.toml | sha256sum | cut -d' ' -f1)
if [[ -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
  log "environment up to date"
  exit 0
fi
PIP=(.venv/bin/python -m pip install -q --disable-pip-version-check)
log "installing pinned torch (never resolved unpinned)"
"${PIP[@]}" torch==2.14.1 torchvision==0.29.1
log "installing pinned dependencies"
"${PIP[@]}" -r requirements/pins.txt
log "installing the core and the plugin distributions (editable)"
"${PIP[@]}" --no-deps -e . -e plugins/clip -e plugins/dino -e plugins/depth_anything
.venv/bin/python -c "import cv2, torch, torchvision, timm, transformers, mani_skill, spatialactor_core" \
  || { log "import check failed" >&2; exit 1; }
echo "$want" > "$stamp"
log "done"
