#!/usr/bin/env bash
# Re-pins the Python dependencies: requirements.txt and requirements-gateway.txt say what the
# project needs, requirements.lock and requirements-gateway.lock the exact versions that
# scripts/setup.sh and the gateway's image install. Run after changing a requirements file.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
TOOLS="$(mktemp -d)"
trap 'rm -rf "$TOOLS"' EXIT
python3 -m venv "$TOOLS"
"$TOOLS/bin/pip" install -q --disable-pip-version-check pip-tools
for req in requirements requirements-gateway; do
  "$TOOLS/bin/pip-compile" -q --strip-extras --no-emit-index-url --no-emit-find-links \
    --output-file "$req.lock" "$req.txt"
done
