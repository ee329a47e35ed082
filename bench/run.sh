#!/usr/bin/env bash
# `make bench`: every benchmark, each printing its figures and the command that reproduces them.
# Run a script alone for its options (e.g. `bench/chapter4.py --frames 33`).
set -euo pipefail
cd "$(dirname "$0")"
PY=../.venv/bin/python
if ! "$PY" -c "import matplotlib, vtk, trame, trame_vtk" 2>/dev/null; then
  echo "bench: installing bench/requirements.txt into .venv" >&2
  "$PY" -m pip install -q -r requirements.txt
fi
"$PY" chapter4.py
"$PY" chapter5.py
"$PY" chapter6.py
"$PY" large.py
"$PY" vtk_peer.py
"$PY" gateway.py
"$PY" trame_peer.py
"$PY" client.py
"$PY" motion.py
"$PY" rungs.py
"$PY" balance.py
"$PY" features.py
"$PY" filters.py
# The cluster's socket decoders, fuzzed much longer than `make test` does.
echo "fuzz: RENDASUNDER_FUZZ_ITERATIONS=2000000 build/bin/rendasunder_cluster_tests --gtest_filter='Fuzz.*'"
RENDASUNDER_FUZZ_ITERATIONS=${RENDASUNDER_FUZZ_ITERATIONS:-2000000} ../build/bin/rendasunder_cluster_tests --gtest_filter='Fuzz.*'
"$PY" fuzz.py
