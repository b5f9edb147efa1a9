# The two entry points of README.md: `make demo` (set up and run the main job) and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test lint format bench

$(BIN)/tlswarm: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(BIN)/tlswarm

setup: $(BIN)/tlswarm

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

test: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(MYPY)
	$(BIN)/python -m pytest -q

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(MYPY)

format: setup
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: setup
	$(BIN)/python -m benchmarks
