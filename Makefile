# The two commands: `make run` and `make test`. Both install what is missing first.
BUILD ?= build
DATA ?= data
PY := .venv/bin/python

.PHONY: setup build run test bench golden format clean

setup:
	@bash scripts/setup.sh

build: setup
	@cmake -S . -B $(BUILD) -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
	@cmake --build $(BUILD)

# For now: a picture of the bundled dataset from the command line renderer.
run: build
	@$(BUILD)/bin/rendasunder-render --meta $(DATA)/invesalius_cranium_ct/meta.json --tf bone \
	  --shading --orbit 30 15 2.2 --size 800x600 --out ct_head.png --stats
	@echo "wrote ct_head.png"

test: build
	@cd $(BUILD) && ctest --output-on-failure -j2
	@$(PY) -m pytest -q tests/python

bench: build
	@bash bench/run.sh

# Rewrites the golden images under tests/golden/ from the current renderer.
golden: build
	@RENDASUNDER_UPDATE_GOLDEN=1 $(BUILD)/bin/rendasunder_core_tests --gtest_filter='*Golden*'
	@echo "golden images rewritten in tests/golden/: look at them before committing"

clean:
	rm -rf $(BUILD)
