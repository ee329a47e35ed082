# The render cluster: rendasunder-coordinator and rendasunder-worker (and rendasunder-render) in
# one image. Build from the repository root:
#   docker build -f deploy/cluster.Dockerfile -t rendasunder/cluster .
# CPU baseline: x86-64-v3 (AVX2, FMA; Intel Haswell / AMD Excavator and later). The AVX-512 packet
# kernel is compiled separately and chosen at run time where the CPU has it.
FROM debian:12 AS build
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
    && cmake --build build --target rendasunder-coordinator rendasunder-worker rendasunder-render

FROM debian:12-slim
RUN apt-get update && apt-get install -y --no-install-recommends \
      libgomp1 libpng16-16 libturbojpeg0 libprotobuf32 libzmq5 \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home /nonexistent rendasunder
COPY --from=build /src/build/bin/rendasunder-coordinator /src/build/bin/rendasunder-worker \
     /src/build/bin/rendasunder-render /usr/local/bin/
COPY --from=build /src/flightpaths /usr/local/share/rendasunder/flightpaths
ENV RENDASUNDER_FLIGHTPATHS=/usr/local/share/rendasunder/flightpaths
USER rendasunder
# Datasets: folders with a meta.json each, mounted read-only.
VOLUME ["/data"]
EXPOSE 7000 7001
CMD ["rendasunder-coordinator", "--data", "/data", "--bind", "0.0.0.0", "--port", "7000"]
