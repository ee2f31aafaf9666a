# The verbs people type. Everything runs in a project venv that `make` creates.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: serve test lint check bench openapi docs clean fuzz

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[test]'
	touch $(STAMP)

serve: $(STAMP)
	$(VENV)/bin/imutwin serve

test: $(STAMP)
	$(VENV)/bin/ruff check sim_core service tests bench tools
	$(VENV)/bin/mypy
	$(VENV)/bin/pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check sim_core service tests bench tools
	$(VENV)/bin/mypy

# A long schemathesis run (tests/test_fuzz.py): every boundary case of the coverage phase plus
# FUZZ_EXAMPLES generated cases per operation (8 operations: >= 10,000 cases), seed FUZZ_SEED.
FUZZ_EXAMPLES ?= 1500
FUZZ_SEED ?= 20261216
fuzz: $(STAMP)
	IMUTWIN_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) IMUTWIN_FUZZ_SEED=$(FUZZ_SEED) $(VENV)/bin/pytest tests/test_fuzz.py -p no:cacheprovider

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
