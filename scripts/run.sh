#!/usr/bin/env bash
# `make run`: a local render cluster over the datasets in $RENDASUNDER_DATA (default data/), a
# first picture of the bundled CT head rendered through it, then the cluster in the foreground
# until Ctrl-C. PORT sets the coordinator's client port (workers use PORT+1).
set -euo pipefail
cd "$(dirname "$0")/.."
DATA="${RENDASUNDER_DATA:-data}"
PORT="${PORT:-7000}"
WORKERS="${WORKERS:-2}"
build/bin/rendasunder-cluster --workers "$WORKERS" --threads 1 --data "$DATA" --port "$PORT" &
cluster=$!
trap 'kill -TERM $cluster 2>/dev/null; wait $cluster 2>/dev/null' INT TERM EXIT
for _ in $(seq 60); do
  if build/bin/rendasunder-render --coordinator "tcp://127.0.0.1:$PORT" \
      --dataset invesalius_cranium_ct --data "$DATA" --tf bone --shading \
      --eye 330 560 150 --center 122 122 75 --up 0 0 1 --size 800x600 --timeout 5 \
      --out ct_head.png 2>/dev/null; then
    echo "render cluster at tcp://127.0.0.1:$PORT with $WORKERS workers; wrote ct_head.png"
    echo "render more: build/bin/rendasunder-render --coordinator tcp://127.0.0.1:$PORT --dataset invesalius_cranium_ct --orbit 30 15 2 --out view.jpg"
    echo "Ctrl-C stops the cluster"
    wait $cluster
    exit 0
  fi
  sleep 0.5
done
echo "run: the cluster did not answer at tcp://127.0.0.1:$PORT" >&2
exit 1
