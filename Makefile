# The commands of the README: `make demo` (the main job), `make test` and `make lint`; each sets up first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test protos lint bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt scripts/setup_system.sh
	scripts/setup_system.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt -e '.[dev,qt,learn,scans,milvus]'
	touch $(STAMP)

demo: setup
	$(BIN)/cloudsketch demo --out out/demo

test: setup
	$(BIN)/pytest -q

protos: setup
	$(BIN)/python scripts/gen_protos.py

# The linter, the formatter's check ([tool.ruff.format]) and the type checker ([tool.mypy]).
lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

bench: setup
	$(BIN)/python -m bench.core_bench

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache .mypy_cache
