# Two commands do all the set-up on a fresh machine (README):
#   make demo   -- venv, install, run the main job on the digital twin
#   make test   -- venv, install with the dev extras, lint + the whole test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip --disable-pip-version-check -q

.PHONY: demo test lint format bench fuzz clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Re-install whenever the project's metadata changes.
$(VENV)/.installed-demo: pyproject.toml | $(BIN)/python
	$(PIP) install -e '.[fem]'  # the demo runs the FBG forward model (PyNiteFEA)
	touch $@

$(VENV)/.installed-dev: pyproject.toml | $(BIN)/python
	$(PIP) install -e '.[dev]'
	touch $@ $(VENV)/.installed-demo

demo: $(VENV)/.installed-demo
	$(BIN)/antmet demo

lint: $(VENV)/.installed-dev
	$(BIN)/ruff check src tests bench
	$(BIN)/ruff format --check src tests bench

test: lint
	$(BIN)/python -m pytest -q

format: $(VENV)/.installed-dev
	$(BIN)/ruff format src tests bench
	$(BIN)/ruff check --fix src tests bench

bench: $(VENV)/.installed-dev
	@for f in bench/[!_]*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

# >= 20 000 mutated inputs across every reader: counts of clean errors, accepted inputs, crashes
fuzz: $(VENV)/.installed-dev
	$(BIN)/python bench/fuzz.py --inputs 20000

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache
