# RendAsunder on one host with containers: a coordinator, WORKERS workers and the gateway.
#   docker compose up --build --scale worker=4        # then open http://localhost:8000/
# Datasets come from ${RENDASUNDER_DATA:-./data} (folders with a meta.json each; `make setup`
# puts the bundled CT head in ./data). deploy/README.md has the details and the settings.
version: "3.8"

x-cluster-image: &cluster-image
  image: rendasunder/cluster:latest
  build:
    context: .
    dockerfile: deploy/cluster.Dockerfile

services:
  coordinator:
    <<: *cluster-image
    command: ["rendasunder-coordinator", "--data", "/data", "--bind", "0.0.0.0", "--port", "7000",
              "--replication", "${REPLICATION:-2}", "--lb-threshold", "${LB_THRESHOLD:-0.8}"]
    volumes:
      - "${RENDASUNDER_DATA:-./data}:/data:ro"
    healthcheck:
      test: ["CMD", "bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/7000"]
      interval: 10s
      timeout: 3s
      retries: 3
    restart: unless-stopped
    deploy:
      resources:
        limits: {cpus: "1", memory: 2g}

  worker:
    <<: *cluster-image
    # Peers reach each worker at its container address, on its tile port.
    command: ["bash", "-c", "exec rendasunder-worker --coordinator tcp://coordinator:7001 --data /data
              --host $$(hostname -i) --tile-port 7100 --threads ${WORKER_THREADS:-2}
              --memory-budget ${WORKER_MEMORY_BUDGET:-0}"]
    volumes:
      - "${RENDASUNDER_DATA:-./data}:/data:ro"
    depends_on: [coordinator]
    healthcheck:
      test: ["CMD", "bash", "-c", "exec 3<>/dev/tcp/$$(hostname -i)/7100"]
      interval: 10s
      timeout: 3s
      retries: 3
    restart: unless-stopped
    deploy:
      replicas: 2
      resources:
        limits: {cpus: "${WORKER_THREADS:-2}", memory: "${WORKER_MEMORY_LIMIT:-4g}"}

  gateway:
    image: rendasunder/gateway:latest
    build:
      context: .
      dockerfile: deploy/gateway.Dockerfile
    environment:
      RENDASUNDER_COORDINATOR: tcp://coordinator:7000
      RENDASUNDER_DEFAULT_DATASET: "${RENDASUNDER_DEFAULT_DATASET:-invesalius_cranium_ct}"
      RENDASUNDER_TOKEN: "${RENDASUNDER_TOKEN:-}"
      # The gateway binds 0.0.0.0 in its container and will not serve that without a token.
      # Published on loopback only (BIND), RENDASUNDER_INSECURE=1 lets it run without one.
      RENDASUNDER_INSECURE: "${RENDASUNDER_INSECURE:-}"
    ports:
      - "${BIND:-127.0.0.1}:${PORT:-8000}:8000"   # loopback unless BIND says otherwise
    volumes:
      - "${RENDASUNDER_DATA:-./data}:/data:ro"
      - gateway-state:/var/lib/rendasunder
    depends_on: [coordinator]
    healthcheck:
      test: ["CMD", "curl", "-fs", "http://127.0.0.1:8000/readyz"]
      interval: 10s
      timeout: 3s
      retries: 6
    restart: unless-stopped
    deploy:
      resources:
        limits: {cpus: "1", memory: 1g}

volumes:
  gateway-state:
