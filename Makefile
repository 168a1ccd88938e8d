# The two commands: `make test` and (with the replay work) `make demo`.
# Each sets up .venv itself; a second run with nothing changed skips the install.
VENV ?= .venv
PY := $(VENV)/bin/python
PYTEST_ARGS ?=

.PHONY: setup test lock clean

setup:
	@bash tools/bootstrap.sh

test: setup
	$(PY) -m pytest $(PYTEST_ARGS)

lock: setup
	@bash tools/freeze_lock.sh

clean:
	rm -rf $(VENV) build install log .pytest_cache
