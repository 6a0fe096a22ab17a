# Two commands for a fresh machine with Python 3.11 and make: `make demo` and `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-dev

.PHONY: demo test test-fast install bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# The main job on the built-in synthesiser: trains a model, renders a held-out take, runs the
# pipeline and prints where the outputs are (ACTION=handshake|push|pull, OUT=folder).
ACTION ?= handshake
OUT ?= demo-output
demo: $(STAMP)
	$(BIN)/vfriend demo --action $(ACTION) --out $(OUT)

test: $(STAMP)
	$(BIN)/python -m pytest

test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow"

bench: $(STAMP)
	@for script in bench/*.py; do echo "== $$script"; $(BIN)/python $$script || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache

# Regenerate the served OpenAPI document (a test fails when openapi.yaml and the app differ).
.PHONY: openapi
openapi: $(STAMP)
	$(BIN)/python -c "from service.app import write_openapi; write_openapi('openapi.yaml')"
