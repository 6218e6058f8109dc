# tirepipe: every target builds its own environment first (make setup is idempotent).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO_LOGS ?= demo/logs
DEMO_OUT ?= demo/out
LOGS ?= $(DEMO_LOGS)
OUT ?= $(DEMO_OUT)
SEED ?= 1

# rerun sends no usage data: the SDK honours RERUN_TELEMETRY_ENABLED, the 0.41 CLI only CI
export RERUN_TELEMETRY_ENABLED := false
export TELEMETRY_ENABLED := false
export MPLBACKEND := Agg

.PHONY: setup demo test bench lint run ingest features report clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip==25.3
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: setup
	$(BIN)/tirepipe generate --campaign demo --seed $(SEED) $(DEMO_LOGS)
	$(BIN)/tirepipe ingest $(DEMO_LOGS) --out $(DEMO_OUT)
	$(BIN)/tirepipe features $(DEMO_OUT)
	$(BIN)/tirepipe validate $(DEMO_OUT) $(DEMO_LOGS)
	$(BIN)/tirepipe report $(DEMO_OUT)
	@echo "demo campaign: $(DEMO_LOGS)   ingested: $(DEMO_OUT)/ingested   features: $(DEMO_OUT)/features"
	@echo "report: $(DEMO_OUT)/reports/index.html   recordings: $(DEMO_OUT)/recordings/*.rrd"

test: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python -m benchmarks

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

run: setup
	$(BIN)/tirepipe run $(LOGS) --out $(OUT)

ingest: setup
	$(BIN)/tirepipe ingest $(LOGS) --out $(OUT)

features: setup
	$(BIN)/tirepipe features $(OUT)

report: setup
	$(BIN)/tirepipe report $(OUT)

clean:
	rm -rf $(OUT)
