#!/usr/bin/env bash
# `make run`: the whole service on this machine, in the foreground until Ctrl-C.
#   a render cluster (coordinator + WORKERS workers) over the datasets in $RENDASUNDER_DATA
#   (default data/, where setup put the bundled CT head), and the gateway on 127.0.0.1:$PORT
#   (default 8000) in front of it. The coordinator listens on $COORDINATOR_PORT (default 7000;
#   workers use the port after it).
# SIGINT/SIGTERM stop every process this script started.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA="$(realpath "${RENDASUNDER_DATA:-data}")"
PORT="${PORT:-8000}"
COORDINATOR_PORT="${COORDINATOR_PORT:-7000}"
WORKERS="${WORKERS:-2}"
BUILD="$(realpath "${RENDASUNDER_BUILD:-build}")"

pids=()
stop() {
  trap - INT TERM EXIT
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
}
trap 'stop; exit 0' INT TERM
trap stop EXIT

"$BUILD/bin/rendasunder-cluster" --workers "$WORKERS" --threads 1 --data "$DATA" \
  --port "$COORDINATOR_PORT" &
pids+=($!)
(cd server && RENDASUNDER_COORDINATOR="tcp://127.0.0.1:$COORDINATOR_PORT" RENDASUNDER_DATA="$DATA" \
   RENDASUNDER_BUILD="$BUILD" exec ../.venv/bin/python -m gateway --host 127.0.0.1 --port "$PORT") &
pids+=($!)

for _ in $(seq 120); do
  if curl -fs "http://127.0.0.1:$PORT/readyz" >/dev/null 2>&1; then
    echo
    echo "RendAsunder is up: open http://127.0.0.1:$PORT/"
    echo "  API docs  http://127.0.0.1:$PORT/docs"
    echo "  snapshot  curl -o head.png 'http://127.0.0.1:$PORT/api/v1/datasets/invesalius_cranium_ct/snapshot?tf=bone&shading=true'"
    echo "Ctrl-C stops the gateway, the coordinator and the workers."
    wait -n "${pids[@]}" || true
    echo "run: a process exited; stopping the rest" >&2
    exit 1
  fi
  for p in "${pids[@]}"; do
    kill -0 "$p" 2>/dev/null || { echo "run: a process failed to start" >&2; exit 1; }
  done
  sleep 0.5
done
echo "run: the gateway did not become ready at http://127.0.0.1:$PORT/readyz" >&2
exit 1
