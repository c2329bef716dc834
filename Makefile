# Two commands set everything up on a fresh machine: `make demo` and `make test`.
# Both create the virtual environment in .venv when it is missing.
VENV ?= .venv
PY := $(VENV)/bin/python
BIN := $(VENV)/bin
STAMP := $(VENV)/.ikt-installed

.PHONY: setup demo test lint typecheck unit bench fuzz clean

setup: $(STAMP)

$(STAMP): setup.py constraints.txt
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first, pinned, so nothing can resolve a CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/ikt demo

lint: $(STAMP)
	$(BIN)/ruff check ikt_ros test launch setup.py

typecheck: $(STAMP)
	$(BIN)/mypy

unit: $(STAMP)
	$(BIN)/pytest -q

test: lint typecheck unit

# The seeded fuzz loop of the suite, 20 times longer, under a 4 GB address-space limit
# (issue 13: no hostile input may need more).
fuzz: $(STAMP)
	ulimit -v 4000000 && IKT_FUZZ_SCALE=20 $(BIN)/pytest -q -p no:cacheprovider test/test_fuzz.py

bench: $(STAMP)
	$(BIN)/ikt bench --json bench.json --overwrite

clean:
	rm -rf $(VENV) build install log .pytest_cache .mypy_cache .ruff_cache
