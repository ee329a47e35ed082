#!/usr/bin/env bash
# Install what is missing to build and test RendAsunder on Debian 12, then
# fetch the default dataset. Idempotent; quiet when nothing is missing.
set -euo pipefail

# apt packages needed to build and test (append here: zmq, protobuf, chromium…)
APT_PACKAGES=(
  cmake
  ninja-build
  g++
  pkg-config
  libgtest-dev
  libpng-dev
  libturbojpeg0-dev
  nlohmann-json3-dev
  ca-certificates
  libprotobuf-dev protobuf-compiler
  libzmq3-dev cppzmq-dev
  curl
  chromium fonts-liberation
  docker-compose
)

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

log() { echo "setup: $*" >&2; }

as_root() {
  if [[ "$(id -u)" -eq 0 ]]; then
    "$@"
  elif command -v sudo >/dev/null 2>&1; then
    sudo "$@"
  else
    log "need root for: $* (run as root or install sudo)"
    return 1
  fi
}

# --- apt ---------------------------------------------------------------------
missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  status="$(dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null || true)"
  [[ "$status" == "install ok installed" ]] || missing+=("$pkg")
done
if ((${#missing[@]})); then
  log "installing apt packages: ${missing[*]}"
  as_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive \
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

# --- Python venv -------------------------------------------------------------
VENV="$ROOT/.venv"
# The exact versions of requirements.lock (scripts/lock.sh writes it from requirements.txt), as
# `npm ci` installs package-lock.json: a fresh machine next month builds the same thing.
REQ="$ROOT/requirements.lock"
STAMP="$VENV/.requirements.sha256"
if [[ ! -x "$VENV/bin/python" ]]; then
  log "creating $VENV"
  python3 -m venv "$VENV"
fi
req_hash="$(sha256sum "$REQ" | cut -d' ' -f1)"
if [[ ! -f "$STAMP" || "$(cat "$STAMP")" != "$req_hash" ]]; then
  log "installing Python packages from requirements.lock"
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$REQ"
  echo "$req_hash" >"$STAMP"
fi

# --- npm (client-web) --------------------------------------------------------
WEB="$ROOT/client-web"
if [[ -f "$WEB/package.json" ]]; then
  need_npm=0
  if [[ ! -d "$WEB/node_modules" ]]; then
    need_npm=1
  elif [[ -f "$WEB/package-lock.json" && "$WEB/package-lock.json" -nt "$WEB/node_modules" ]]; then
    need_npm=1
  elif [[ ! -f "$WEB/package-lock.json" && "$WEB/package.json" -nt "$WEB/node_modules" ]]; then
    need_npm=1
  fi
  if ((need_npm)); then
    if [[ -f "$WEB/package-lock.json" ]]; then
      log "npm ci in client-web"
      (cd "$WEB" && npm ci --no-audit --no-fund --loglevel=error)
    else
      log "npm install in client-web"
      (cd "$WEB" && npm install --no-audit --no-fund --loglevel=error)
    fi
    touch "$WEB/node_modules"
  fi
fi

# --- default dataset ---------------------------------------------------------
"$VENV/bin/python" "$ROOT/scripts/fetch_dataset.py" --quiet
