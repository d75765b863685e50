# The README's two commands: `make demo` (set up, run the main job) and `make test` (set up, run the tests).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= runs/demo

.PHONY: setup demo test lint docs

$(BIN)/tcmdp: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# The CPU build of torch first: it meets the deep extra's lower bound, so pip keeps it.
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[all,dev]"
	touch $(BIN)/tcmdp

setup: $(BIN)/tcmdp

# The exact theory stage first: it answers in seconds, the sweep's training takes minutes.
demo: setup
	$(BIN)/tcmdp --help
	$(BIN)/tcmdp theory solve --model pendulum --n-theta 21 --n-thdot 21 --n-torque 5 --out $(OUT)/theory
	$(BIN)/tcmdp schedules --out $(OUT)/schedules
	$(BIN)/tcmdp sweep demo --out $(OUT)

test: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q -n 2 --dist loadfile
	# The learning and numeric torch tests again, on the float code paths of the other CPU kinds.
	$(BIN)/python tests/float_paths.py

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# The API reference and the docs/ pages as a static site (warnings are errors, as in the tests).
docs: setup
	NO_MKDOCS_2_WARNING=1 $(BIN)/python -m mkdocs build --strict --site-dir site
	@echo "HTML: $(CURDIR)/site/index.html (or: $(BIN)/python -m mkdocs serve)"
