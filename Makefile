# Two commands: `make demo` and `make test`. Each creates .venv on first use.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python

.PHONY: demo test bench bench-peers fit-picture clean

# Each stamp is remade when its requirements file is newer, but pip runs (and the stamp is
# touched) only if a pin is not installed (scripts/requirements_met.py): a git worktree's
# .venv may link to a shared one, whose stamps are older than the worktree's files.
define install
	@if $(PY) scripts/requirements_met.py $(1); then echo "$(VENV): $(1) already installed"; \
	else $(PY) -m pip install --quiet -r $(1) && touch $@; fi
endef

$(VENV)/.runtime: requirements.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	@$(PY) scripts/requirements_met.py requirements.txt 2>/dev/null || \
	$(PY) -m pip install --quiet --upgrade pip
	$(call install,requirements.txt)

$(VENV)/.blender: $(VENV)/.runtime requirements-blender.txt
	$(call install,requirements-blender.txt)

$(VENV)/.test: $(VENV)/.blender requirements-test.txt
	$(call install,requirements-test.txt)

# Also rewrites the README's pictures in docs/images (mu.png, checkerboard.png, demo_render.jpg).
demo: $(VENV)/.blender
	$(PY) scripts/demo.py --out out/demo --docs docs/images
	$(PY) scripts/demo_blender.py --demo out/demo --docs docs/images

# The README's fit picture (docs/images/fit_vs_teichmuller.jpg): ICT's neutral face wearing the
# Surrey face's UV grid through the Teichmueller map and through the fit (needs ../shared/data).
fit-picture: $(VENV)/.blender
	$(PY) scripts/fit_picture.py --docs docs/images

# On every core (pytest-xdist), at most 4; a test file stays on one worker (--dist loadfile),
# so its module fixtures (the extension zips, the installed run, the demo) are made once.
test: $(VENV)/.test
	$(PY) -m pytest -q -n auto --maxprocesses 4 --dist loadfile tests

bench: $(VENV)/.runtime
	$(PY) benchmarks/bench_disk_conformal_map.py
	$(PY) benchmarks/bench_landmark_map.py
	$(PY) benchmarks/bench_register.py
	$(PY) benchmarks/bench_dense_landmarks.py
	$(PY) benchmarks/bench_validate.py
	$(PY) benchmarks/bench_transfer.py
	$(PY) benchmarks/bench_heads.py
	$(PY) benchmarks/bench_unfold.py

# The peers (MeshMonk, trimesh's non-rigid ICP) in their own environment, never the
# project's; then every method side by side (benchmarks/bench_fit.py, in .venv).
PEERS_VENV := .venv-peers

$(PEERS_VENV)/.peers: benchmarks/requirements-peers.txt
	@test -x $(PEERS_VENV)/bin/python || $(PYTHON) -m venv $(PEERS_VENV)
	$(PEERS_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(PEERS_VENV)/bin/python -m pip install --quiet -r benchmarks/requirements-peers.txt
	@touch $@

# BENCH_ARGS goes to both, e.g. make bench-peers BENCH_ARGS="--pairs ict_smile --repeat 1".
BENCH_ARGS ?=
bench-peers: $(PEERS_VENV)/.peers $(VENV)/.runtime
	$(PEERS_VENV)/bin/python benchmarks/bench_peers.py $(BENCH_ARGS)
	$(PY) benchmarks/bench_fit.py $(BENCH_ARGS)

clean:
	rm -rf out build dist
