# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-host test-vcan bench bytecode clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# The project's .pyc written before its processes start: Python writes none itself where
# PYTHONDONTWRITEBYTECODE is set, and every process would compile the project again (tools/compile_bytecode.py).
bytecode: $(STAMP)
	$(PY) tools/compile_bytecode.py

demo: bytecode
	$(VENV)/bin/clutch-bench run demo --pace 1

# The host tier first, then the real SocketCAN tier (on the host when its kernel has vcan,
# otherwise inside a throwaway virtual machine; tools/vcan_tier.sh says which path it took).
test: test-host
	$(MAKE) test-vcan

test-vcan: bytecode
	bash tools/vcan_tier.sh

test-host: bytecode
	$(PY) -m pytest -q

bench: bytecode
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) build *.egg-info
