# CRT companion. `make setup` builds .venv from environment.lock; `make paper` runs the main job;
# `make test` runs the tests (nbval included); `make lab` opens JupyterLab on notebooks/.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
PROFILE ?= default
STAMP := $(VENV)/.setup-done

.PHONY: setup paper test lab lock bench clean-venv

setup: $(STAMP)

# Idempotent: re-runs only when the lock or pyproject changes.
$(STAMP): environment.lock pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --disable-pip-version-check -r environment.lock
	$(VPY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(VPY) -m ipykernel install --sys-prefix --name python3 --display-name "Python 3 (crt)" >/dev/null
	touch $(STAMP)

# The job times itself from before its setup (results/notebooks/timing.json, the README's timing paragraph).
paper:
	@started=$$(date +%s.%N); $(MAKE) --no-print-directory setup && \
	CRT_METEOR_SERVER=1 $(VENV)/bin/crt reproduce --profile $(PROFILE) --job-started $$started

# Both share one METEOR process across their processes (crt_core/evaluation/meteor_server.py).
test: setup
	CRT_METEOR_SERVER=1 $(VPY) -m pytest -q -n auto --dist loadfile tests
	CRT_METEOR_SERVER=1 CRT_SOLUTIONS=1 $(VPY) -m pytest -q --nbval-lax --nbval-current-env -p no:cacheprovider notebooks/ --nbval-kernel-name python3

lab: setup
	$(VENV)/bin/jupyter lab --notebook-dir=notebooks --no-browser $$( [ "$$(id -u)" = 0 ] && echo --allow-root )

bench: setup
	$(VENV)/bin/crt bench

# Regenerate the exact pins from pyproject.toml (needs network to PyPI).
lock: setup
	$(VENV)/bin/pip-compile --quiet --extra dev --strip-extras --no-emit-index-url --no-emit-find-links \
		--output-file environment.lock pyproject.toml
	sed -i 's/^torch==\(2\.13\.0\)+cpu/torch==\1/' environment.lock

clean-venv:
	rm -rf $(VENV)
