#!/usr/bin/env bash
# `make bench`: every benchmark, each printing its figures and the command that reproduces them.
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python bench/axisorbit.py "$@"
