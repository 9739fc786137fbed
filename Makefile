# The README's two set-up commands: `make bench` (main job) and `make test`.
# Both create .venv on first use and are quick once it is set up.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: bench bench-quick study test docs lint install clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first, exactly this pin: the CPU wheel (an unpinned torch pulls a CUDA build)
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev,docs,rl]'
	touch $(STAMP)

install: $(STAMP)

# controlled vs random on two hard scenarios, about a minute on 2 cores (`prefcvae bench --preset full`: every mode)
bench: $(STAMP)
	$(BIN)/prefcvae bench --out runs/bench

bench-quick: $(STAMP)
	$(BIN)/prefcvae bench --preset quick --out runs/bench-quick

study: $(STAMP)
	$(BIN)/prefcvae study --out runs/study

test: $(STAMP)
	$(BIN)/python -m pytest -q

# the documentation site (docs/, mkdocs.yml) into build/site; --strict: a broken link or page fails
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict -d build/site

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
