# Two commands on a fresh machine:  `make demo` (main job on the built-in default) and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= demo_out

.PHONY: install demo test lint format docs clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	# The CPU build first: a bare `torch` requirement would pull a CUDA build of several GB.
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e '.[dev]'
	touch $@

install: $(VENV)/.installed

demo: install
	@echo "demo: the synthetic town and build-shards are not built yet; printing the record contract."
	$(VENV)/bin/nova-data schema --format arrow

test: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	# pytest exits 5 when it collects nothing: a test run that ran no test is a failure.
	$(PY) -m pytest $(PYTEST_ARGS); status=$$?; \
	if [ $$status -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; \
	exit $$status

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: install
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

docs: install
	$(PY) tools/gen_record_doc.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
