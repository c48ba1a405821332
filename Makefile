# The two commands of the README: `make demo` and `make test`. Both create the virtualenv
# and install what they need (idempotently: a stamp file records the install).
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.h2a-installed
PRESET ?= mini
OUT ?= h2a

.PHONY: demo test install clean

$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch pinned exactly: a bare `torch` or a range fetches a multi-GB CUDA build.
	$(BIN)/python -m pip install -q "torch==2.13.0"
	$(BIN)/python -m pip install -q -e ".[render,test,ray]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/h2a demo --preset $(PRESET) --out $(OUT)

test: $(STAMP)
	# the leaderboard test renders its page in Debian's headless Chromium (installed if missing, as root)
	bash scripts/ensure_chromium.sh
	$(BIN)/python -m pytest -q -p no:cacheprovider

clean:
	rm -rf $(VENV) build *.egg-info
