# PointZero toolkit. `make demo` and `make test` work on a fresh clone.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# A CPU build of torch, installed before the project so that pip never pulls a
# CUDA build on a CPU machine. On the reference machine pip finds this CPU wheel
# locally; elsewhere pass the CPU index, e.g.
#   make test TORCH_PIP_ARGS="--index-url https://download.pytorch.org/whl/cpu"
# or TORCH_SPEC=torch on a GPU machine.
TORCH_SPEC ?= torch==2.13.0
TORCH_PIP_ARGS ?=
DEMO ?= demo
# the episode `make demo` draws, exports to MCAP and to USD (a cloth episode: actuators too)
DEMO_EPISODE ?= cloth-s655263838-000000

.PHONY: install demo test lint docs data-page perf perf-gpu gpu-kit leaderboard clean

install: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet $(TORCH_PIP_ARGS) "$(TORCH_SPEC)"
	$(BIN)/python -m pip install --quiet -e ".[all]"
	touch $@

# Plan the paper's mix, generate a small one on every core (with test scenes), validate it,
# summarize it, plot it, load batches, draw and export one episode, score the analytic entries
# (rigid-fit as a submitter would: predicted from the split's inputs folder, then scored).
demo: install
	$(BIN)/pz generate mix --dry-run --frames 2.9M
	$(BIN)/pz generate mix --frames 240 --out $(DEMO)/data --seed 0 --episodes-per-shard 8 \
		--set cloth.garment.target_vertices=300
	$(BIN)/pz generate test-scene --out $(DEMO)/data --num-episodes 8 --seed 0 --episodes-per-shard 8
	$(BIN)/pz validate $(DEMO)/data
	$(BIN)/pz info $(DEMO)/data
	$(BIN)/pz stats $(DEMO)/data --out $(DEMO)/stats
	$(BIN)/python examples/load_batches.py $(DEMO)/data
	$(BIN)/pz show $(DEMO)/data --episode $(DEMO_EPISODE) --out $(DEMO)/views/episode.png \
		--video $(DEMO)/views/episode.mp4
	$(BIN)/pz convert $(DEMO)/data --to mcap --out $(DEMO)/views/mcap --episode $(DEMO_EPISODE) \
		--no-progress
	$(BIN)/pz export usd $(DEMO)/data --episode $(DEMO_EPISODE) --out $(DEMO)/views/episode.usdc
	@echo "views of $(DEMO_EPISODE): $(DEMO)/views/episode.png and .mp4 (any image viewer or" \
		"player), $(DEMO)/views/mcap/$(DEMO_EPISODE).mcap (Foxglove: Open local file)," \
		"$(DEMO)/views/episode.usdc (Blender 4.4+, Omniverse, usdview); see docs/viewing.md"
	$(BIN)/pz bench split $(DEMO)/data --split all --name demo --num-points 1024 \
		--out $(DEMO)/split.json
	for m in static nearest-track; do \
		$(BIN)/pz bench run $(DEMO)/data --model $$m --split-file $(DEMO)/split.json \
			--samples 10 --out $(DEMO)/results/$$m.json --no-progress || exit 1; \
	done
	$(BIN)/pz bench export-inputs $(DEMO)/data --split-file $(DEMO)/split.json \
		--out $(DEMO)/inputs --no-progress
	$(BIN)/pz bench predict $(DEMO)/inputs --model rigid-fit \
		--out $(DEMO)/submissions/rigid-fit.zarr --no-progress
	$(BIN)/pz bench score $(DEMO)/data $(DEMO)/submissions/rigid-fit.zarr \
		--split-file $(DEMO)/split.json --out $(DEMO)/results/rigid-fit.json --no-progress
	$(BIN)/pz bench table $(DEMO)/results/static.json $(DEMO)/results/nearest-track.json \
		$(DEMO)/results/rigid-fit.json
	$(BIN)/pz bench table $(DEMO)/results/*.json --format latex > $(DEMO)/results/table.tex
	$(BIN)/pz bench leaderboard $(DEMO)/results --out $(DEMO)/site
	@echo "leaderboard: open $(DEMO)/site/index.html in a browser; LaTeX table: $(DEMO)/results/table.tex"

test: install
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

lint: install
	$(BIN)/ruff check .

# Refresh the tables that docs/format.md, reference_model.md and generators.md embed from the
# code (the writers are in tools/docs).
docs: install
	$(BIN)/python -m tools.docs.format --write docs/format.md
	$(BIN)/python -m tools.docs.reference_model --write docs/reference_model.md
	$(BIN)/python -m tools.docs.generators docs/generators.md --write

# docs/data.md: the data's distributions per category and subtype, and the static entry
# beside the paper's near-zero-motion row (tools/docs/data_page.py). Generates its episodes at
# the default configs from seeds no config was tuned on (resumable: written episodes are
# skipped), then writes the page and its plots (docs/img/data/). About an hour on 2 cores.
DATA_PAGE ?= .cache/data-page
DATA_PAGE_EPISODES ?= 24
data-page: install
	for g in cloth articulated rigid; do \
		$(BIN)/pz generate $$g --out $(DATA_PAGE)/$$g --num-episodes $(DATA_PAGE_EPISODES) \
			--seed 40000 --no-progress || exit 1; done
	$(BIN)/python -m tools.docs.data_page $(DATA_PAGE)/cloth $(DATA_PAGE)/articulated \
		$(DATA_PAGE)/rigid --json $(DATA_PAGE)/figures.json

# Measure and rewrite docs/performance.md (minutes; not part of the tests).
perf: install
	$(BIN)/python -m tools.perf.compression
	$(BIN)/python -m tools.perf.loader
	$(BIN)/python -m tools.perf.cli

# On a GPU machine: training and sampling throughput of the reference model.
perf-gpu: install
	$(BIN)/python -m tools.perf.reference_gpu --out reference_gpu.json

# The kit a bare GPU machine takes (docs/gpu.md): wheels it lacks and the short run's data,
# into .gpukit/ (ignored; about 6 minutes on 2 cores, resumable), then its travel-size check.
gpu-kit: install
	$(BIN)/python -m tools.gpu.kit build
	$(BIN)/python -m tools.gpu.kit check

# The first learned leaderboard (docs/leaderboard.md): data, a pinned held-out split, PointZero
# and the four learned baselines trained for LEADERBOARD_STEPS steps each, every entry scored.
# Two to three hours with two lanes on 2 cores (see docs/leaderboard.md); resumable.
LEADERBOARD_STEPS ?= 1000
leaderboard: install
	@echo "make leaderboard: several hours on 2 cores (not timed since pointzero-fm and the 9-step rollouts); progress below; resumable"
	$(BIN)/python -m tools.leaderboard_run --steps $(LEADERBOARD_STEPS) --write-doc

clean:
	rm -rf $(VENV) $(DEMO) .pytest_cache .ruff_cache *.egg-info
