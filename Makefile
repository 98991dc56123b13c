# The two commands of the README. Each creates .venv if missing and installs what it needs.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PACKAGES := shared services/mushroom services/camera services/pi services/drive lab
PYPROJECTS := $(addsuffix /pyproject.toml,$(PACKAGES))

.PHONY: demo test lint install clean

$(STAMP): $(PYPROJECTS) requirements-dev.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -r requirements-dev.txt \
		-e shared -e 'services/mushroom[fast]' -e 'services/camera[sim]' -e 'services/pi[plot]' \
		-e 'services/drive[hw]' -e lab
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/antcar demo --out out/demo

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP) lint
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
