# Two commands for a newcomer (see README):  make demo   |   make test
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install demo test test-slow test-fast up clean

$(STAMP): requirements.txt requirements-dev.txt pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	# torch first and pinned: an unpinned torch would pull a multi-GB CUDA build from PyPI
	$(BIN)/pip install -q torch==2.14.1 torchvision==0.29.1
	$(BIN)/pip install -q -r requirements-dev.txt
	$(BIN)/pip install -q --no-deps -e .
	touch $(STAMP)

install: $(STAMP)

demo: install            ## set up and run the end-to-end demo on the embedded default
	$(BIN)/c4l demo --quick

test: install            ## set up and run lint, architecture contracts and the default test suite
	$(BIN)/ruff check shared services tests bench
	$(BIN)/lint-imports
	$(BIN)/pytest -q -m "not slow"

test-slow: install       ## the slow suites (the paper detectors' overfit, bench-row, service and toy-demo runs; the README's Using-it run; the kill-and-resume training jobs); CI runs them too
	$(BIN)/pytest -q -m slow

test-fast: install       ## the same without the end-to-end toy demo, for quick local loops
	$(BIN)/pytest -q -m "not e2e and not slow"

up: install
	$(BIN)/c4l up

clean:
	rm -rf var .pytest_cache
