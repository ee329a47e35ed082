# The two commands: `make run` and `make test`. Both install what is missing first.
BUILD ?= build
ASAN_BUILD ?= build-asan
DATA ?= data
PY := .venv/bin/python

.PHONY: setup build run test bench golden format clean

setup:
	@bash scripts/setup.sh

build: setup
	@cmake -S . -B $(BUILD) -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
	@cmake --build $(BUILD)

# For now: a picture of the bundled dataset (the CT head, face towards +Y, top towards +Z) from
# the command-line renderer.
run: build
	@$(BUILD)/bin/rendasunder-render --meta $(DATA)/invesalius_cranium_ct/meta.json --tf bone \
	  --shading --eye 330 560 150 --center 122 122 75 --up 0 0 1 --size 800x600 \
	  --out ct_head.png --stats
	@echo "wrote ct_head.png"

# Unit and image tests, the same again under AddressSanitizer and UndefinedBehaviorSanitizer,
# then the Python tests (the CLI as a process, also sanitized; the dataset fetcher).
test: build
	@cd $(BUILD) && ctest --output-on-failure -j2
	@cmake -S . -B $(ASAN_BUILD) -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
	  -DRENDASUNDER_SANITIZE=ON >/dev/null
	@cmake --build $(ASAN_BUILD)
	@cd $(ASAN_BUILD) && UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
	  ctest --output-on-failure -j2
	@$(PY) -m pytest -q tests/python
	@RENDASUNDER_BUILD=$(ASAN_BUILD) $(PY) -m pytest -q tests/python/test_render_cli.py \
	  tests/python/test_cluster.py

bench: build
	@bash bench/run.sh

# Rewrites the golden images under tests/golden/ from the current renderer.
golden: build
	@RENDASUNDER_UPDATE_GOLDEN=1 $(BUILD)/bin/rendasunder_core_tests --gtest_filter='*Golden*'
	@echo "golden images rewritten in tests/golden/: look at them before committing"

clean:
	rm -rf $(BUILD) $(ASAN_BUILD)
