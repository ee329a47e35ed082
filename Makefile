# The two commands: `make run` and `make test`. Both install what is missing first.
BUILD ?= build
ASAN_BUILD ?= build-asan
DATA ?= data
PY := .venv/bin/python

.PHONY: setup build run test bench golden clean

setup:
	@bash scripts/setup.sh

build: setup
	@cmake -S . -B $(BUILD) -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
	@cmake --build $(BUILD)
	@cd client-web && npm run --silent build >/dev/null

# The whole service with the bundled dataset: render cluster and gateway on 127.0.0.1:8000, up
# until Ctrl-C (PORT, WORKERS, COORDINATOR_PORT and RENDASUNDER_DATA override the defaults).
run: build
	@bash scripts/run.sh

# Unit and image tests, the same again under AddressSanitizer and UndefinedBehaviorSanitizer,
# then the Python tests (the CLI as a process, also sanitized; the dataset fetcher).
test: build
	@cd client-web && npm test --silent
	@cd $(BUILD) && ctest --output-on-failure -j2
	@cmake -S . -B $(ASAN_BUILD) -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
	  -DRENDASUNDER_SANITIZE=ON >/dev/null
	@cmake --build $(ASAN_BUILD)
	@cd $(ASAN_BUILD) && UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
	  ctest --output-on-failure -j2
	@$(PY) -m pytest -q tests/python
	@RENDASUNDER_BUILD=$(ASAN_BUILD) $(PY) -m pytest -q tests/python/test_render_cli.py \
	  tests/python/test_cluster.py tests/python/test_cluster_hosts.py

bench: build
	@bash bench/run.sh

# Rewrites the golden images under tests/golden/ from the current renderer.
golden: build
	@RENDASUNDER_UPDATE_GOLDEN=1 $(BUILD)/bin/rendasunder_core_tests --gtest_filter='*Golden*'
	@echo "golden images rewritten in tests/golden/: look at them before committing"

clean:
	rm -rf $(BUILD) $(ASAN_BUILD)
