# jou — the two commands: `make report` and `make test` (see README). Both set up .venv first.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell cat environment.txt pyproject.toml | cksum | cut -d' ' -f1)

.DEFAULT_GOAL := help
.PHONY: help venv data report test docs lab clean

help:  ## list the targets
	@awk 'BEGIN {FS = ":.*## "} /^[a-z-]+:.*## / {printf "  make %-8s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

UV     := $(VENV)/bin/uv
PIP    := $(PY) -m pip install --quiet --disable-pip-version-check

# uv (pinned in environment.txt, installed by pip) downloads the pins in parallel and installs them,
# byte-compiled on all cores (else each of make test's concurrent processes compiles the same modules
# on first import: minutes of CPU): ≈ 17 s instead of pip's 1.5-4 min; if uv fails, pip does it all
$(STAMP): environment.txt pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@if $(PIP) $$(grep -m1 '^uv==' environment.txt) \
	    && $(UV) pip install --quiet --compile-bytecode --python $(PY) -r environment.txt \
	    && $(UV) pip install --quiet --python $(PY) --no-deps --no-build-isolation -e . ; then \
	  echo "make venv: installed environment.txt with uv"; \
	else \
	  echo "make venv: uv failed; installing with pip"; \
	  $(PIP) -r environment.txt && $(PIP) --no-deps --no-build-isolation -e . ; \
	fi
	@rm -f $(VENV)/.installed-* && touch $@

venv: $(STAMP)  ## create .venv from environment.txt (exact pins; with uv, pip if uv fails) and install jou_lib editable

data: $(STAMP)  ## make the default datasets under data/ side by side (simulated bags; skipped when made by the same code)
	$(PY) tools/make_data.py

report: data  ## run every notebook (two at a time, a fresh kernel each), write figures/ and build/report/
	$(PY) tools/report.py

test: data  ## unit tests, notebook checks (nbval, lax) and structure checks
	$(PY) -m pytest -q -n auto --dist loadfile tests notebooks --nbval-lax --nbval-sanitize-with tests/nbval_sanitize.cfg -p no:cacheprovider

docs: $(STAMP)  ## build the documentation site into build/docs (MkDocs, --strict: a warning is an error; about 3 s)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict --quiet

lab: $(STAMP)  ## open JupyterLab on the notebooks
	$(VENV)/bin/jupyter lab notebooks/

clean:  ## remove build/ and the simulated data (keeps .venv)
	rm -rf build data/sim
