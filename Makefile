# The two entry points of README.md: `make demo` (set up and run the main job) and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup dev demo test lint format bench

# `make demo` installs the runtime only: the package and its dependencies (zenoh, mcap, numpy,
# scipy, pymunk, ...). `make demo EXTRAS=viz` adds rerun for `tlswarm view`.
EXTRAS ?=
$(BIN)/tlswarm: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.$(if $(EXTRAS),[$(EXTRAS)])'
	touch $(BIN)/tlswarm

# `make test` (and lint, format, bench) add the dev stack: pytest, ruff, mypy, and the test
# oracles Spot and Storm, rerun, matplotlib (pyproject's `dev` extra).
DEV := $(VENV)/.tlswarm-dev
$(DEV): $(BIN)/tlswarm pyproject.toml
	$(BIN)/pip install -q -e '.[dev]'
	touch $(DEV)

setup: $(BIN)/tlswarm
dev: $(DEV)

demo: setup
	$(BIN)/tlswarm run examples/swarm.toml --out runs

# mypy cannot see pyproject's package-dir through the editable install's import hook, so it
# reads the package from a tree of links to the folders (pyproject's mypy_path; build/ is
# gitignored). Every tlswarm.<name> = "<folder>" entry of package-dir becomes one link.
TYPETREE := build/typecheck/tlswarm
# The whole package: strict on core, wire and agents, default checks elsewhere (pyproject).
MYPY_TARGETS ?= -p tlswarm
MYPY := rm -rf $(TYPETREE) && mkdir -p $(TYPETREE) \
	&& for f in tlswarm/*.py tlswarm/py.typed; do ln -s ../../../$$f $(TYPETREE)/; done \
	&& $(BIN)/python -c 'import tomllib; d = tomllib.load(open("pyproject.toml", "rb")); \
	print(*(k + " " + v for k, v in d["tool"]["setuptools"]["package-dir"].items() \
	if k.count(".") == 1), sep="\n")' \
	| while read pkg dir; do ln -s ../../../$$dir $(TYPETREE)/$${pkg\#tlswarm.}; done \
	&& $(BIN)/python -m mypy $(MYPY_TARGETS)

test: dev
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(MYPY)
	$(BIN)/python -m pytest -q

lint: dev
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(MYPY)

format: dev
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: dev
	$(BIN)/python -m benchmarks
