# `make demo` and `make test` set everything up on a fresh machine: they create .venv if it is
# missing, install nmc there (torch pinned to the CPU wheel, see requirements.lock) and run.
# `make test` also installs web/node_modules (`npm ci`, versions pinned by web/package-lock.json)
# and runs the JavaScript decoder's and the viewer's tests with node (the browser tests need
# /usr/bin/chromium and skip without it).

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.nmc-installed
NODE   ?= node
NPM    ?= npm
WEB_STAMP := web/node_modules/.nmc-installed
# The node test files (node --test on the folder would also run the helper scripts beside them).
WEB_TESTS = $$(find test -name '*.test.mjs' -o -name '*.test.js' | sort)

.PHONY: demo setup test test-python test-web lint clean

$(STAMP): pyproject.toml requirements.lock
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps -e .
	touch $(STAMP)

$(WEB_STAMP): web/package.json web/package-lock.json
	@command -v $(NPM) >/dev/null || { echo "make: $(NPM) not found: install Node.js >= 18 (with npm) for the JavaScript tests" >&2; exit 1; }
	cd web && $(NPM) ci --no-audit --no-fund
	touch $(WEB_STAMP)

setup: $(STAMP) $(WEB_STAMP)

demo: $(STAMP)
	$(VENV)/bin/nmc demo

# web/node_modules first (the Python suite also runs the JavaScript decoder), then the Python
# suite, then the node tests. Without npm the JavaScript tests are skipped with a message.
test: $(STAMP)
	@if command -v $(NPM) >/dev/null && command -v $(NODE) >/dev/null; then \
		$(MAKE) --no-print-directory $(WEB_STAMP); \
	else \
		echo "make test: node/npm not found: the JavaScript and browser tests are skipped (install Node.js >= 18)" >&2; \
	fi
	$(PY) -m pytest -q
	@if [ -f $(WEB_STAMP) ] && command -v $(NODE) >/dev/null; then \
		cd web && NMC_PYTHON="$(abspath $(PY))" $(NODE) --test $(WEB_TESTS); \
	fi

test-python: $(STAMP)
	$(PY) -m pytest -q

test-web: $(STAMP) $(WEB_STAMP)
	cd web && NMC_PYTHON="$(abspath $(PY))" $(NODE) --test $(WEB_TESTS)

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache web/node_modules
