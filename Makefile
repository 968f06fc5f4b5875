# `make demo` and `make test` set everything up on first use (into .venv/).
VENV   := .venv
PYTHON := $(VENV)/bin/python
MUG     = $$($(PYTHON) -c 'import pybullet_data; print(pybullet_data.getDataPath())')/objects/mug.urdf

.PHONY: setup demo test test-core clean

setup:
	@bash tools/setup.sh

demo: setup
	$(VENV)/bin/aa annotate $(MUG) --skills grasp

test: setup
	$(VENV)/bin/pytest -q test

test-core: setup
	$(VENV)/bin/pytest -q test/core

clean:
	rm -rf build annotations .pytest_cache
