# Two entry points that do all set-up on a fresh machine:
#   make bench  - the main job: agv bench (every controller, PPO included, on every scenario) on
#                 shipped defaults, into benchmarks/results/bench/ (replaced on each run), the
#                 same on the highway-env ids into benchmarks/results/bench_highway/ and in
#                 setpoint mode into benchmarks/results/bench_setpoint/, and
#                 agv reproduce (the thesis's tables) into benchmarks/results/reproduce/; then
#                 their tables and plots into docs/results/ and README's headline table
#   make test   - everything: ruff, mypy, the docs build (strict), the whole pytest suite, and the
#                 RLlib test in an environment of its own (.venv-rllib: RLlib pins its Gymnasium)
# and: make test-fast (unit tests only), make perf (the speed benchmarks, published into
# docs/results/perf/), make docs (the site into site/), make reproduce (the thesis's tables)
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: bench perf reproduce test test-fast test-rllib lint docs install aot clean

$(STAMP): pyproject.toml setup.py Makefile
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first, pinned: the CPU build on this machine's disk (a range would fetch a CUDA build)
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[tune,sb3,train,zoo,sweep,highway,bench,dev,docs]"
	touch $(STAMP)

install: $(STAMP)

# RLlib pins its own Gymnasium (ray 2.61: gymnasium 1.2.2), so it gets an environment of its own
RLLIB_VENV ?= .venv-rllib
RLLIB_STAMP := $(RLLIB_VENV)/.installed

$(RLLIB_STAMP): pyproject.toml setup.py Makefile
	$(PY) -m venv $(RLLIB_VENV)
	$(RLLIB_VENV)/bin/pip install -q --upgrade pip
	$(RLLIB_VENV)/bin/pip install -q torch==2.13.0
	$(RLLIB_VENV)/bin/pip install -q -e ".[rllib]" "pytest>=8"
	touch $(RLLIB_STAMP)

# the ahead-of-time kernels (agv_env/_backend.py): built at install, rebuilt here after a kernel edit
aot: $(STAMP)
	$(BIN)/python -m agv_env._aot_build --if-stale

HIGHWAY_IDS := agv_env/Highway-v0 agv_env/Racetrack-v0 agv_env/HighwayLaneKeeping-v0
# on the highway-env roads (whose traffic costs most of the run): every law's presets but the
# path-tracking baselines' tuned ones, and every learned algorithm (all its shipped seeds)
HIGHWAY_CONTROLLERS := stsmc-ga stsmc-pso fopid-ga fopid-pso pid-ga pid-pso stsmc-default fopid-default \
	pid-default pure-pursuit stanley lqr mpc ppo sac td3

# in setpoint mode (the servo between the controller and the motors): the anchors and the PPO
# setpoint seeds, whose steering total variation against STSMC default's is their chattering
SETPOINT_CONTROLLERS := stsmc-pso stsmc-default pid-pso lqr mpc ppo

bench: $(STAMP) aot
	$(BIN)/agv bench --out benchmarks/results/bench --force
	$(BIN)/agv bench --scenarios $(HIGHWAY_IDS) --controllers $(HIGHWAY_CONTROLLERS) --no-heatmap \
		--out benchmarks/results/bench_highway --force
	$(BIN)/agv bench --modes setpoint --controllers $(SETPOINT_CONTROLLERS) --no-heatmap \
		--out benchmarks/results/bench_setpoint --force
	$(BIN)/agv reproduce --out benchmarks/results/reproduce --force --quiet
	$(BIN)/python benchmarks/publish.py bench

reproduce: $(STAMP)
	$(BIN)/agv reproduce --out benchmarks/results/reproduce --force

perf: $(STAMP) aot
	$(BIN)/python benchmarks/bench_env.py
	$(BIN)/python benchmarks/bench_tuning.py
	$(BIN)/python benchmarks/controller_report.py
	$(BIN)/python benchmarks/bench_train.py
	$(BIN)/python benchmarks/bench_highway.py
	$(BIN)/python benchmarks/publish.py perf

lint: $(STAMP)
	$(BIN)/ruff check agv_env controllers train tests benchmarks setup.py
	$(BIN)/mypy
	$(BIN)/mypy setup.py

# the documentation site; --strict turns a broken link, anchor or API reference into an error
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet --site-dir site

test: $(STAMP) aot lint docs test-rllib
	SDL_VIDEODRIVER=dummy $(BIN)/python -m pytest -q --durations=15

# the RLlib helper (agv_env/rllib.py) and a short RLlib PPO run, in the RLlib environment
test-rllib: $(RLLIB_STAMP) aot
	AGV_ENV_REQUIRE_RLLIB=1 $(RLLIB_VENV)/bin/python -m pytest -q tests/cli/test_rllib.py

# the inner loop: unit tests only (no training runs, kill tests or end-to-end benchmark runs)
test-fast: $(STAMP) aot
	SDL_VIDEODRIVER=dummy $(BIN)/python -m pytest -q -m "not slow"

clean:
	rm -rf $(VENV) $(RLLIB_VENV) build site *.egg-info agv_env/_aot.*.so
