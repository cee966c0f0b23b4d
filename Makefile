# Two entry points (README): `make book` builds the book, `make test` runs every test.
# Both create the pinned environment in .venv first when it is missing or out of date.
PYTHON  ?= python3
VENV    ?= .venv
PY      := $(VENV)/bin/python
PROFILE ?= quick
STAMP   := $(VENV)/.installed

.PHONY: env notebooks book test lock clean

env: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -c constraints.txt pip setuptools wheel
	$(PY) -m pip install --quiet -c constraints.txt --no-build-isolation -e '.[book,test]'
	$(PY) -m pip check
	touch $@

# Execute every notebook with papermill into book/notebooks (PROFILE=quick|paper).
notebooks: env
	$(PY) tools/run_notebooks.py --profile $(PROFILE)

# Render the executed notebooks as HTML (book/_build/html/index.html).
book: notebooks
	$(VENV)/bin/jupyter-book build book --config _config.yml --path-output book --warningiserror --keep-going

# Unit tests, then nbval on the executed notebooks (one pytest run).
test: notebooks
	$(PY) -m pytest

lock: env
	{ echo '# The pinned environment (pip -c constraints.txt). Regenerate: make lock'; \
	  $(PY) -m pip freeze --all --exclude-editable | sed 's/+cpu$$//'; } > constraints.txt.new
	mv constraints.txt.new constraints.txt

clean:
	rm -rf book/notebooks book/_build
