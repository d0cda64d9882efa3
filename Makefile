# Two commands: `make demo` and `make test`. Each creates .venv on first use.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python

.PHONY: demo test bench clean

$(VENV)/.runtime: requirements.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	@touch $@

$(VENV)/.test: $(VENV)/.runtime requirements-test.txt
	$(PY) -m pip install --quiet -r requirements-test.txt
	@touch $@

demo: $(VENV)/.runtime
	$(PY) scripts/demo.py --out out/demo

test: $(VENV)/.test
	$(PY) -m pytest -q tests

bench: $(VENV)/.runtime
	$(PY) benchmarks/run_all.py

clean:
	rm -rf out build dist
