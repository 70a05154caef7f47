# Two commands do all set-up on a fresh machine:
#   make demo   a recorded, summarized, plotted simulated swarm run
#   make test   the whole test suite (what CI runs, via .ci/run)
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out/demo

.PHONY: demo test lint bench figures clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[all]'
	touch $(STAMP)

# The main job: a 12-guardian fig5 swarm as real processes over Zenoh, recorded to MCAP, then
# verified bit for bit, analysed and plotted. Outputs land in $(OUT)/ (ignored by git).
MOSQUITO := $(VENV)/bin/mosquito
demo: $(STAMP)
	mkdir -p $(OUT)
	$(MOSQUITO) run --scenario fig5 --agents 12 --seed 1 --duration 20 --record $(OUT)/run.mcap
	$(MOSQUITO) verify $(OUT)/run.mcap
	$(MOSQUITO) analyze $(OUT)/run.mcap
	$(MOSQUITO) plot $(OUT)/run.mcap -o $(OUT)/run.png
	@echo "demo: recording $(OUT)/run.mcap, plot $(OUT)/run.png"

test: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check agent simulator logs ground_station tests bench

bench: $(STAMP)
	$(PY) bench/run_all.py

# Regenerates the few pictures committed under docs/img/ and the sweep results under docs/data/
# (the sweeps take about 30 minutes on 2 cores).
figures: $(STAMP)
	mkdir -p out/figures
	$(MOSQUITO) theory --plot docs/img/fig3.png
	$(MOSQUITO) run --scenario fig5 --agents 12 --seed 1 --duration 20 --record out/figures/demo.mcap
	$(MOSQUITO) plot out/figures/demo.mcap -o docs/img/logs-plot.png
	$(MOSQUITO) run --scenario testbed --seed 7 --duration 14 --record out/figures/tb7.mcap
	$(MOSQUITO) animate out/figures/tb7.mcap -o docs/img/run.gif --start 3 --end 13 --fps 10 --size 360
	$(PY) bench/make_figures.py --img docs/img --data docs/data

clean:
	rm -rf $(VENV) out *.egg-info
