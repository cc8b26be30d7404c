# shmp: every set-up step lives here. Two commands on a fresh machine:
#   make demo    environment + synthetic data + model + report
#   make test    environment + the whole test suite (make test-fast: the fast part)
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
SHMP   := $(VENV)/bin/shmp
PRESET ?= demo
DATA   ?=
JOBS   ?= 2
SEED   ?= 0
# SCHEDULER=tcp://host:8786: run the experiments' parallel work on that Dask scheduler's workers
SCHEDULER ?=
# MEMORY=4GB: bound every SVM's training matrix (features read from the cache a frame at a time)
MEMORY ?=
# ROI=support-plane: code, train and label only the superpixels off the support plane (the rest is background)
ROI ?=
export NUMBA_CACHE_DIR ?= $(CURDIR)/.cache/numba

.PHONY: venv demo test test-fast bench known novel features table22 table33 table35 clutter table41 real clean data default-model default-cnn default-cnn-capture

$(VENV)/.installed: pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (set PYTHON=...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q 'torch==2.13.0+cpu' || $(PY) -m pip install -q 'torch>=2.2'
	$(PY) -m pip install -q -e '.[test,cnn]'
	$(PY) -m pip install -q --no-deps pysodmetrics
	touch $@

venv: $(VENV)/.installed

# one pytest worker per core, at most 4 (pytest-xdist; each worker builds the session's fixtures once)
TEST_WORKERS ?= -n auto --maxprocesses 4

test: venv
	$(PY) -m pytest -q $(TEST_WORKERS) tests

# the fast tests (under 2 minutes): no slow, cluster or subprocess tests
test-fast: venv
	$(PY) -m pytest -q $(TEST_WORKERS) tests -m "not slow and not cluster and not subprocess"

# synthetic data of a preset, generated once; data_synth/demo-v9: the demo preset with 9 views of each tool
data_synth/demo-v%/manifest.json: | venv
	$(SHMP) generate --preset demo --views $* --out data_synth/demo-v$* --seed $(SEED)

data_synth/%/manifest.json: | venv
	$(SHMP) generate --preset $* --out data_synth/$* --seed $(SEED)

data: data_synth/$(PRESET)/manifest.json

# experiments: DATA=<UMD root> to run on real data, PRESET=tiny|demo|thesis for size
# table41 (CNN against CNN + material, thesis chapter 4) runs on the extended synthetic data (data_synth/<preset>-extended)
EXPERIMENTS := known novel features table22 table33 table35 clutter table41
$(EXPERIMENTS): venv
	$(PY) -m shmp.experiments $@ --preset $(PRESET) --jobs $(JOBS) --seed $(SEED) \
	    $(if $(SCHEDULER),--scheduler $(SCHEDULER),) $(if $(MEMORY),--memory $(MEMORY),) $(if $(ROI),--roi $(ROI),) \
	    $(if $(DATA),--data $(DATA),) --out experiments/runs/$@$(if $(filter demo,$(PRESET)),,-$(PRESET))

demo: venv
	$(PY) -m shmp.experiments.demo --out demo --jobs $(JOBS) $(if $(DATA),--data $(DATA),)

bench: venv
	$(PY) -m pip install -q spams-bin || echo "spams-bin not installable here: benchmarks run without it"
	$(PY) bench/run_all.py

# the model shipped in shmp/resources/models/ (same data and seed, same bytes): All + CRF, demo preset, trained on the
# category_split training tools of the synthetic demo data with 9 views per tool; the SVM's temperature refitted
# on the 47 shipped real frames (4 augmented copies each) for the highest F^w of their maps
default-model: data_synth/demo-v9/manifest.json
	$(SHMP) train --data data_synth/demo-v9 --calibration-data shmp/resources/real_sample --augment 4 \
	    --split category_split --features all --preset demo --seed 0 --jobs $(JOBS) --out shmp/resources/models/shmp.npz

# the shipped CNN (the model of shmp predict with shmp[cnn]), make real METHOD=cnn's nested recipe on all 47 frames: a
# base network trained on synthetic frames only, of the 51 test tools of category_split, with the catalogue's part
# sizes (24000 steps, about 2.3 hours on one core of this 2-core machine), then fine-tuned 600 steps on the 47 shipped real frames with 4
# augmented copies each and on synthetic frames sized by the rule on those frames (build/part_ranges.json), its
# temperature (alone or with logit offsets, as halves of their tools choose: --calibration-criterion auto)
# fitted on the real frames (about 8 minutes); default-cnn-capture: the same with half the synthetic
# frames under other capture conditions (cloth supports, close-range and other-lab sensors), for such scenes
build/cnn-base.npz: | venv
	mkdir -p build
	$(PY) bench/cnn_real.py 24000 build/cnn-base.npz
build/part_ranges.json: | venv
	mkdir -p build
	$(PY) -m shmp.synthetic.qa.calibration --write-ranges build/part_ranges.json
default-cnn: build/cnn-base.npz build/part_ranges.json
	$(SHMP) train --method cnn --init build/cnn-base.npz --data shmp/resources/real_sample --augment 4 \
	    --calibration-data shmp/resources/real_sample --calibration-criterion auto --split category_split --steps 600 --seed 0 \
	    --part-ranges build/part_ranges.json --out shmp/resources/models/cnn.npz
default-cnn-capture: build/cnn-base.npz build/part_ranges.json
	$(SHMP) train --method cnn --init build/cnn-base.npz --data shmp/resources/real_sample --augment 4 \
	    --calibration-data shmp/resources/real_sample --calibration-criterion auto --split category_split --steps 600 --seed 0 \
	    --part-ranges build/part_ranges.json --capture-fraction 0.5 --out shmp/resources/models/cnn-capture.npz

clean:
	rm -rf demo experiments/runs .cache

# real frames of unseen tools: synthetic + the shipped real frames, each scored by models that never saw its tool
# (VIEWS=N: turntable views per synthetic tool when DATA is not given; default 9 at the demo preset)
# (ADAPT=1: the synthetic + real model learns shared weights plus a deviation for the real frames)
REAL ?=
VIEWS ?=
ADAPT ?=
METHOD ?=
CNN_BASE ?=
CNN_PARAM ?=
real: venv
	$(PY) -m shmp.experiments.real --preset $(PRESET) --jobs $(JOBS) --seed $(SEED) \
	    $(if $(DATA),--data $(DATA),) $(if $(REAL),--real $(REAL),) $(if $(VIEWS),--views $(VIEWS),) \
	    $(if $(ADAPT),--adapt-domains,) $(if $(METHOD),--method $(METHOD),) $(if $(CNN_BASE),--cnn-base $(CNN_BASE),) \
	    $(if $(CNN_PARAM),--cnn-param $(CNN_PARAM),) \
	    --out experiments/runs/real$(if $(filter demo,$(PRESET)),,-$(PRESET))$(if $(METHOD),-$(METHOD),)
