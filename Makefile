PY ?= python3.11
VENV ?= .venv
TORCH_INDEX ?=
BIN := $(VENV)/bin

.PHONY: setup demo test bench clean

$(BIN)/fieldsdk: pyproject.toml
	@command -v $(PY) >/dev/null 2>&1 || { echo "need $(PY) on PATH (or run: make PY=python3 ...)"; exit 1; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# the CPU build of torch first, so no dependency can pull a CUDA build (where pip's own
	# indexes offer none, give PyTorch's: make setup TORCH_INDEX=https://download.pytorch.org/whl/cpu)
	$(BIN)/python -m pip install -q "torch==2.13.0" $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(BIN)/fieldsdk

setup: $(BIN)/fieldsdk

demo: setup
	$(BIN)/fieldsdk demo --out out/demo

test: setup
	$(BIN)/python -m pytest

bench: setup
	$(BIN)/python benchmarks/bench_initializer.py

clean:
	rm -rf $(VENV) out build *.egg-info
