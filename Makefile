# Two entry points (README "Quick start"): `make demo` and `make test`.
# Both create .venv on first use and install the project into it.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test install clean

# The [detector] extra (mediapipe, for `eval.run --detector mediapipe`) and the [bodies]
# extra (anny, the realistic bodies) are installed with --no-deps, the lists read from
# pyproject.toml: see the notes there.
$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null || { echo "error: $(PY) not found; this project needs Python 3.11 (set PY=/path/to/python3.11)"; exit 2; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	$(BIN)/python -m pip install --quiet --no-deps $$($(BIN)/python -c 'import tomllib; d = tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]; print(" ".join(d["detector"] + d["bodies"]))')
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m synth.render --scene boxing --cams 4 --overlay --overwrite
	$(BIN)/python -m eval.run synth_out/

test: $(STAMP)
	$(BIN)/python -m ruff check .
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) synth_out eval_out
