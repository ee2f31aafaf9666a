# The verbs people type. Everything runs in a project venv that `make` creates.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: serve test lint check bench openapi docs clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[test]'
	touch $(STAMP)

serve: $(STAMP)
	$(VENV)/bin/imutwin serve

# the fast tests first (a failure shows in about a minute), then the long statistical runs
# (marker `slow`): both are part of every `make test`, so CI runs them all
test: $(STAMP)
	$(VENV)/bin/ruff check sim_core service tests bench tools
	$(VENV)/bin/mypy
	$(VENV)/bin/pytest -m "not slow"
	$(VENV)/bin/pytest -m slow

lint: $(STAMP)
	$(VENV)/bin/ruff check sim_core service tests bench tools
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(PY) bench/bench_core.py
	$(PY) bench/bench_service.py

openapi: $(STAMP)
	$(VENV)/bin/imutwin openapi -o openapi/openapi.json

docs: $(STAMP)
	$(PY) tools/plot_dlpf.py
	$(PY) tools/validation_report.py

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
