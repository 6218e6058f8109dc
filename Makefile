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
RUN_OPTS ?=
REPROCESS_OPTS ?=

# rerun sends no usage data: the SDK honours RERUN_TELEMETRY_ENABLED, the 0.41 CLI only CI
export RERUN_TELEMETRY_ENABLED := false
export TELEMETRY_ENABLED := false
export MPLBACKEND := Agg

.PHONY: setup demo test bench lint run ingest features report reprocess status clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip==25.3
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: setup
	$(BIN)/tirepipe generate --campaign demo --seed $(SEED) $(DEMO_LOGS)
	$(BIN)/tirepipe run $(DEMO_LOGS) --out $(DEMO_OUT) $(RUN_OPTS)
	$(BIN)/tirepipe validate $(DEMO_OUT) $(DEMO_LOGS)
	@echo "demo campaign: $(DEMO_LOGS)   ingested: $(DEMO_OUT)/ingested   features: $(DEMO_OUT)/features"
	@echo "report: $(DEMO_OUT)/reports/index.html   recordings: $(DEMO_OUT)/recordings/*.rrd"

test: setup
	$(BIN)/python -m pytest -q -n auto --dist loadfile

bench: setup
	$(BIN)/python -m benchmarks

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# make run LOGS=dir OUT=dir [RUN_OPTS="--workers 2" | RUN_OPTS="--scheduler tcp://host:8786"]: every stage,
# incremental through OUT/manifest.sqlite; ingest and features stop after that stage, report is the whole run.
run: setup
	$(BIN)/tirepipe run $(LOGS) --out $(OUT) $(RUN_OPTS)

ingest: setup
	$(BIN)/tirepipe run $(LOGS) --out $(OUT) --until ingest $(RUN_OPTS)

features: setup
	$(BIN)/tirepipe run $(LOGS) --out $(OUT) --until features $(RUN_OPTS)

report: setup
	$(BIN)/tirepipe run $(LOGS) --out $(OUT) $(RUN_OPTS)

# make reprocess OUT=dir [REPROCESS_OPTS="--since 7d --stage features --all --workers 2"]: the log folder
# and config come from OUT/sources.json.
reprocess: setup
	$(BIN)/tirepipe reprocess $(OUT) $(REPROCESS_OPTS)

status: setup
	$(BIN)/tirepipe status $(OUT)

# make clean OUT=dir removes one tirepipe OUT folder. It refuses an empty OUT, /, this folder, your home,
# a folder that holds files but nothing of an OUT (manifest.sqlite, sources.json, ingested/ ...) and an
# OUT that a running tirepipe holds locked.
clean:
	@out='$(strip $(OUT))'; \
	if [ -z "$$out" ]; then echo "make clean: OUT is empty; give the folder: make clean OUT=dir" >&2; exit 2; fi; \
	if [ ! -e "$$out" ]; then echo "make clean: $$out does not exist; nothing removed"; exit 0; fi; \
	if [ ! -d "$$out" ]; then echo "make clean: refusing to remove $$out: not a folder" >&2; exit 2; fi; \
	real=$$(cd -- "$$out" && pwd -P) || exit 2; \
	if [ "$$real" = / ] || [ "$$real" = "$$(pwd -P)" ] || [ "$$real" = "$$(cd ~ 2>/dev/null && pwd -P)" ]; then \
	  echo "make clean: refusing to remove $$real (OUT=$$out)" >&2; exit 2; fi; \
	marks=; for f in manifest.sqlite sources.json ingested features reports recordings .tirepipe.lock; do \
	  if [ -e "$$real/$$f" ]; then marks=1; fi; done; \
	if [ -z "$$marks" ] && [ -n "$$(ls -A -- "$$real")" ]; then \
	  echo "make clean: refusing to remove $$real: it is not a tirepipe OUT folder" >&2; exit 2; fi; \
	if [ -e "$$real/.tirepipe.lock" ] && command -v flock >/dev/null 2>&1 && ! flock -n "$$real/.tirepipe.lock" true; then \
	  echo "make clean: refusing to remove $$real: a tirepipe run holds its lock" >&2; exit 2; fi; \
	rm -rf -- "$$real" && echo "removed $$real"
