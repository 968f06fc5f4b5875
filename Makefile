# `make demo` and `make test` set everything up on first use (into .venv/).
VENV   := .venv
PYTHON := $(VENV)/bin/python
MUG     = $$($(PYTHON) -c 'import pybullet_data; print(pybullet_data.getDataPath())')/objects/mug.urdf

.PHONY: setup demo test test-core clean

setup:
	@bash tools/setup.sh

demo: setup
	$(VENV)/bin/aa annotate $(MUG) --skills grasp

# the object-level tests on two cores, a file per worker (its module fixtures built once); then the graph tests,
# one at a time: each starts node processes that want both cores. The graph tests run even when the core tests
# fail; make fails when either does.
test: setup
	@status=0; $(VENV)/bin/pytest -q -n 2 --dist loadfile test/core || status=$$?; \
	  $(VENV)/bin/pytest -q test/graph || status=$$?; exit $$status

test-core: setup
	$(VENV)/bin/pytest -q -n 2 --dist loadfile test/core

clean:
	rm -rf build annotations .pytest_cache
