# The two commands of the README: `make demo` and `make test`. Both create .venv if needed and
# install from the committed lock file, so every machine gets the same versions.
#
# requirements.txt pins every package (the project's dependencies and its test tools) with
# their hashes. It is a plain pip requirements file, installed with pip alone; uv only writes it
# (`make lock`, fast and platform-independent with --universal). Regenerate it whenever
# pyproject.toml changes; tests/test_lock.py fails while the lock no longer satisfies it, or
# was written from another pyproject.toml (its first line holds the file's sha256).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
LOCK   := requirements.txt
PIP_VERSION := 26.3.1
UV_VERSION  := 0.13.15

.PHONY: test demo bench lint clean lock test-latest warmup

$(STAMP): pyproject.toml $(LOCK)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade 'pip==$(PIP_VERSION)'
	$(BIN)/python -m pip install --quiet --require-hashes -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps -e .
	$(BIN)/hybridfab warmup
	@touch $(STAMP)

# Compile the numba kernels into their cache (the install does it once; run again after
# `make clean` of __pycache__ folders or a numba upgrade).
warmup: $(STAMP)
	$(BIN)/hybridfab warmup

lint: $(STAMP)
	$(BIN)/ruff check formulations solvers hybridfab tests bench
	$(BIN)/lint-imports

test: lint
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

demo: $(STAMP)
	$(BIN)/hybridfab demo --out out

bench: $(STAMP)
	$(BIN)/python bench/run.py --out out/bench

# Rewrite the lock from pyproject.toml (newest versions its ranges allow), for every platform.
lock:
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet 'uv==$(UV_VERSION)'
	$(BIN)/uv pip compile pyproject.toml --extra test --generate-hashes --universal \
	    --python-version 3.11 --quiet -o $(LOCK)
	$(BIN)/python -c "import hashlib, pathlib; lock = pathlib.Path('$(LOCK)'); \
	    digest = hashlib.sha256(pathlib.Path('pyproject.toml').read_bytes()).hexdigest(); \
	    lock.write_text(f'# written from pyproject.toml sha256 {digest}\n' + lock.read_text())"

# By hand, not in CI: the suite against the newest versions pyproject.toml allows, in a venv
# of its own (.venv-latest), to see what the next `make lock` would bring.
test-latest:
	@test -x .venv-latest/bin/python || $(PYTHON) -m venv .venv-latest
	.venv-latest/bin/python -m pip install --quiet --upgrade pip
	.venv-latest/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -e '.[test]'
	.venv-latest/bin/hybridfab warmup
	.venv-latest/bin/python -m pytest -q -n 2 --dist loadfile

clean:
	rm -rf $(VENV) .venv-latest out .pytest_cache .ruff_cache
