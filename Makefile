# Two entry points (README): `make book` builds the book, `make test` runs every test.
# Both create the pinned environment in .venv first when it is missing or out of date.
PYTHON  ?= python3
VENV    ?= .venv
PY      := $(VENV)/bin/python
PROFILE ?= quick
STAMP   := $(VENV)/.installed

CHROMIUM ?= $(shell command -v chromium || command -v chromium-browser)
SHOTS   := 06-van-der-pol 08-power-4d 09-grown-region

.PHONY: env notebooks sweep html screenshot book test lock clean

env: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -c constraints.txt pip setuptools wheel
	$(PY) -m pip install --quiet --no-compile -c constraints.txt --no-build-isolation -e '.[book,test]'
	@# the bytecode, compiled on every core (pip compiles one file at a time: 90 s of 145 here);
	@# a file a package ships that does not compile is left to Python, as pip leaves it
	-$(PY) -m compileall -q -j 0 $(VENV)/lib > /dev/null
	$(PY) -m pip check
	touch $@

# Execute every notebook with papermill into book/notebooks (PROFILE=quick|paper).
notebooks: env
	$(PY) tools/run_notebooks.py --profile $(PROFILE)

# A small papermill sweep on a local Dask cluster, linked from the book's index
# (book/downloads/ is copied beside the pages).
sweep: env
	$(PY) -m safedoa sweep notebooks/01-safe-doa.md -p grid 41,81 -p samples 100 --profile $(PROFILE) --out book/downloads/sweep

# Render the executed notebooks as HTML (book/_build/html/index.html).
html: notebooks sweep
	$(VENV)/bin/jupyter-book build book --config _config.yml --path-output book --warningiserror --keep-going

# Headless Chromium screenshots of chapters 6, 8 and 11, kept in the build output
# (book/_build/html/screenshots/NAME.png; skipped, saying so, where Debian's chromium is not
# installed: .ci/run installs it).
screenshot: html
	@if [ -n "$(CHROMIUM)" ]; then \
	  mkdir -p book/_build/html/screenshots; \
	  for page in $(SHOTS); do \
	    $(CHROMIUM) --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
	      --disable-background-networking --disable-component-update --disable-sync \
	      --user-data-dir="$$(mktemp -d)" --hide-scrollbars --window-size=1280,3600 \
	      --screenshot=book/_build/html/screenshots/$$page.png \
	      "file://$(CURDIR)/book/_build/html/notebooks/$$page.html" 2>/dev/null \
	    && echo "screenshot: book/_build/html/screenshots/$$page.png"; \
	  done; \
	else echo "screenshots skipped: no chromium (apt-get install chromium)"; fi

book: screenshot

# Unit tests, then nbval on the executed notebooks and checks of the rendered book (one pytest run).
test: book
	$(PY) -m pytest

lock: env
	{ echo '# The pinned environment (pip -c constraints.txt). Regenerate: make lock'; \
	  $(PY) -m pip freeze --all --exclude-editable | sed 's/+cpu$$//'; } > constraints.txt.new
	mv constraints.txt.new constraints.txt

clean:
	rm -rf book/notebooks book/_build book/downloads
