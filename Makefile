# The README's two commands: `make demo` and `make test`. Each sets up .venv when needed.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test mutation setup clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

# The main job: the paper scenario in MuJoCo, video, plots and metrics under renders/paper/.
demo: $(STAMP)
	$(BIN)/mj-transport run paper --out renders/paper

# Lint, types and the test suite.
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	MUJOCO_GL=egl $(BIN)/pytest

# Mutation testing of controllers/ (slow, not run by CI; see [tool.mutmut] in pyproject.toml).
# MUTANTS selects mutants by name, e.g. make mutation MUTANTS='controllers.acbf*'.
MUTANTS ?=
mutation: $(STAMP)
	MUJOCO_GL=egl $(BIN)/mutmut run $(MUTANTS)
	$(BIN)/mutmut results

clean:
	rm -rf $(VENV) renders/*/ *.egg-info mutants/
