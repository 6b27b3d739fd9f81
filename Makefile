# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LINT_STAMP := $(VENV)/.lint-installed
SHELL_SCRIPTS := deploy/cluster/fleet.sbatch .ci/run

.PHONY: demo test test-slow lint clean recordings

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	@# torch first: 2.13.0 is a CPU build on this machine's disk; the project's torch range then installs nothing more
	$(BIN)/pip install -q torch==2.13.0
	@# the optional extras too, so that their tests run rather than skip (none of them replaces torch)
	$(BIN)/pip install -q -e '.[dev,sb3,onnx,bench]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/tadpo demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

# the recorded-drive pool of the table61 `demos` arms: replayed from the packed recordings, each file's sha256 checked
recordings: $(STAMP)
	$(BIN)/tadpo teacher unpack teacher/recordings/clear_train.packed.npz --out runs/demos-clear-train
	$(BIN)/tadpo teacher unpack teacher/recordings/clear_extra.packed.npz --out runs/demos-clear-extra

# the lint tools are an extra of their own, so that `make test` (and CI) installs none of them
$(LINT_STAMP): $(STAMP)
	$(BIN)/pip install -q -e '.[dev,lint]'
	@touch $(LINT_STAMP)

lint: $(LINT_STAMP)
	$(BIN)/ruff check .
	$(BIN)/kubernetes-validate --strict --quiet deploy/cluster/k8s.yaml
	$(BIN)/shellcheck $(SHELL_SCRIPTS)
	$(BIN)/hadolint deploy/cluster/Dockerfile
	$(BIN)/python -m pytest -q tests/deploy/test_cluster_files.py

clean:
	rm -rf $(VENV) runs .pytest_cache
