# The gateway (FastAPI under uvicorn) with the built browser client. Build from the repository
# root:   docker build -f deploy/gateway.Dockerfile -t rendasunder/gateway .
# It carries rendasunder-render too: the gateway asks it for the core's presets, limits and defaults.

# Generated protobuf Python and the CLI.
FROM debian:12 AS native
RUN apt-get update && apt-get install -y --no-install-recommends \
      cmake ninja-build g++ pkg-config libgtest-dev libpng-dev libturbojpeg0-dev \
      nlohmann-json3-dev libprotobuf-dev protobuf-compiler libzmq3-dev cppzmq-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY CMakeLists.txt ./
COPY proto proto
COPY server server
COPY flightpaths flightpaths
RUN cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DRENDASUNDER_NATIVE=OFF \
      -DCMAKE_CXX_FLAGS="-march=x86-64-v3" \
    && cmake --build build --target rendasunder-render rendasunder_proto_python

# The browser client.
FROM node:20-bookworm-slim AS client
RUN apt-get update && apt-get install -y --no-install-recommends protobuf-compiler \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src/client-web
COPY client-web/package.json client-web/package-lock.json ./
RUN npm ci --no-audit --no-fund
COPY proto /src/proto
COPY client-web ./
RUN npm run build

FROM python:3.11-slim-bookworm
RUN apt-get update && apt-get install -y --no-install-recommends \
      libgomp1 libpng16-16 libturbojpeg0 libprotobuf32 libzmq5 curl \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --create-home --home-dir /var/lib/rendasunder rendasunder
WORKDIR /app
COPY requirements-gateway.lock ./
RUN pip install --no-cache-dir -r requirements-gateway.lock
COPY server/gateway server/gateway
COPY server/ingest server/ingest
COPY flightpaths flightpaths
COPY --from=native /src/build/python build/python
COPY --from=native /src/build/bin/rendasunder-render build/bin/rendasunder-render
COPY --from=client /src/client-web/dist client-web/dist
ENV RENDASUNDER_BUILD=/app/build RENDASUNDER_DATA=/data \
    RENDASUNDER_DB=/var/lib/rendasunder/gateway.sqlite3 RENDASUNDER_JOBS=/var/lib/rendasunder/jobs \
    RENDASUNDER_COORDINATOR=tcp://coordinator:7000
USER rendasunder
VOLUME ["/data", "/var/lib/rendasunder"]
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s CMD curl -fs http://127.0.0.1:8000/healthz || exit 1
WORKDIR /app/server
CMD ["python", "-m", "gateway", "--host", "0.0.0.0", "--port", "8000"]
