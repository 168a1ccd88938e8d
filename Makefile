# The two commands: `make demo` (the whole product end to end) and `make test`.
# Each sets up .venv itself; a second run with nothing changed skips the install.
VENV ?= .venv
PY := $(VENV)/bin/python
PYTEST_ARGS ?=

.PHONY: setup demo test lock clean

setup:
	@bash tools/bootstrap.sh

demo: setup
	$(PY) tools/demo.py

# -n auto: one pytest-xdist worker per core (test/conftest.py gives each its share of threads); loadscope runs
# each module on one worker, in one go, so a module's shared trained runs are made once
test: setup
	$(PY) -m pytest -n auto --dist loadscope $(PYTEST_ARGS)

lock: setup
	@bash tools/freeze_lock.sh

clean:
	rm -rf $(VENV) build install log .pytest_cache demo_out
