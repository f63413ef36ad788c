# The README's two commands: `make demo` and `make test`. Each sets itself up.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.setup-stamp
OUT ?= demo_out

.PHONY: setup demo test lint bench docs clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet "torch==2.13.0"
	$(BIN)/python -m pip install --quiet -e ".[test,geo,tiled,train,docs]"
# bytecode now: an editable install has none, and with PYTHONDONTWRITEBYTECODE every
# command would compile it again; numba's kernels compiled once and cached (about 30 s)
	$(BIN)/python -m compileall -q src
	$(BIN)/python -c "import skyroute.perception._moments as m, skyroute.planning as p; m.warmup(); p.warmup()"
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/skyroute demo --out $(OUT)

test: $(STAMP)  # pyproject.toml adds the doctests of src/skyroute (--doctest-modules)
	$(BIN)/ruff check .
	d=$$(mktemp -d) && $(BIN)/mkdocs build --strict --site-dir "$$d"; s=$$?; rm -rf "$$d"; exit $$s
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test,bench]"
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

docs: $(STAMP)  # the docs site into site/ (mkdocs.yml); open site/index.html
	$(BIN)/mkdocs build --strict --site-dir site

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
