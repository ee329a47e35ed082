#!/usr/bin/env bash
# `make bench`: every benchmark, each printing its figures and the command that reproduces them.
# Arguments are passed to none; run a script alone for its options (e.g. --frames 33).
set -euo pipefail
cd "$(dirname "$0")"
../.venv/bin/python chapter4.py
../.venv/bin/python chapter5.py
../.venv/bin/python vtk_peer.py
