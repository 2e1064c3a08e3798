# The two set-up commands of the README: `make demo` (the local 4-robot swarm)
# and `make test` (the whole suite). Both create .venv on first use.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed-stamp
SCENARIO ?= scenarios/paper-scenario1-delta.toml

.PHONY: demo sim test lint bench results experiments system-deps compose-smoke clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "flexform needs Python >= 3.11")'
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -e '.[dev]'
	@touch $(STAMP)

# Debian packages the headless Rerun screenshot needs (CPU Vulkan); best effort,
# only as root on a Debian-like machine. Without them that one test skips.
system-deps:
	@scripts/system-deps

demo: $(STAMP)
	$(VENV)/bin/flexform up $(SCENARIO) --out runs/demo

sim: $(STAMP)
	$(VENV)/bin/flexform sim $(SCENARIO) --out runs/sim

# As root (as CI runs) the Docker image is built and the 4-robot compose swarm
# run first (scripts/compose-smoke, about 3 minutes cold), so what users run in
# Docker is checked, and the compose tests find `docker compose` installed.
test: $(STAMP) system-deps
	$(VENV)/bin/ruff check .
	@if [ "$$(id -u)" = 0 ]; then scripts/compose-smoke; \
	 else echo "make test: not root, so no Docker: scripts/compose-smoke skipped"; fi
	$(VENV)/bin/pytest -q

compose-smoke:
	scripts/compose-smoke

lint: $(STAMP)
	$(VENV)/bin/ruff check .

# The figures of docs/performance.md's main tables (each a module of benchmarks/,
# run from this folder); `make bench BENCH_FLAGS=--tiny` runs them in seconds.
BENCH_FLAGS ?=
bench: $(STAMP)
	$(VENV)/bin/python -m benchmarks.bench_import $(BENCH_FLAGS)
	$(VENV)/bin/python -m benchmarks.bench_engine $(BENCH_FLAGS)
	$(VENV)/bin/python -m benchmarks.bench_latency $(BENCH_FLAGS)
	$(VENV)/bin/python -m benchmarks.bench_lockstep $(BENCH_FLAGS)
	$(VENV)/bin/python -m benchmarks.bench_realtime $(BENCH_FLAGS)
	$(VENV)/bin/python -m benchmarks.bench_agent_start $(BENCH_FLAGS)

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
