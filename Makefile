# Every user-facing target depends on `install`, so each works from a fresh clone with no step before it.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# torch is pinned in the same pip command as everything that needs it: an unpinned torch pulls a
# multi-GB CUDA build. nuscenes-devkit (a test oracle) pins numpy<2, hence --no-deps.
TORCH := torch==2.13.0
DEVKIT := nuscenes-devkit==1.2.0

DATASET ?= synthetic
DATAROOT ?= data/synthetic
VERSION ?= v1.0-trainval
OUT ?= data/shards/$(DATASET)
PYTEST_ARGS ?=
# Extra key=value config overrides for `make preprocess`, e.g. ARGS="superpixels.backend=slic".
ARGS ?=
# VFM=FILE.onnx: semantic superpixels from a model `superflow-pipeline export-vfm` wrote (its sidecar
# FILE.onnx.json beside it supplies the rest).
VFM ?=
ifneq ($(VFM),)
ARGS += superpixels.backend=onnx superpixels.onnx.model_path=$(VFM)
endif

.PHONY: install test demo preprocess synth clean

install: $(STAMP)

$(STAMP): pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -e '.[test,vfm]' $(TORCH)
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps $(DEVKIT)
	touch $(STAMP)

test: install
	$(BIN)/python -m pytest $(PYTEST_ARGS)

synth: install
	$(BIN)/superflow-pipeline synth --out data/synthetic

# The demo: the default world of 2 scenes of 20 s (the last scene validates) at half the LiDAR azimuth
# resolution (~17k returns per sweep, to fit the 15-minute budget), semantic superpixels from its ground
# truth (they feed the temporal losses), then the trainer half (superflow-train demo: pretrain, two
# linear probes, evaluation with temporal voting, report). Timings: see README.md.
DEMO_DIR ?= data/demo
DEMO_WORLD ?= --azimuth-steps 576
# SUPERPIXELS: any semantic backend the temporal losses can train on; feature_clusters is the
# label-free one (k-means on the demo teacher's patch features: make demo SUPERPIXELS=feature_clusters).
SUPERPIXELS ?= synthetic_gt
demo: install
	@start=$$(date +%s); \
	$(BIN)/superflow-pipeline demo --workdir $(DEMO_DIR) --superpixels $(SUPERPIXELS) $(DEMO_WORLD) && \
	$(BIN)/superflow-train demo --data $(DEMO_DIR)/shards --workdir $(DEMO_DIR)/trainer --fresh && \
	echo "make demo: $$(( $$(date +%s) - start )) s in total"

preprocess: install
ifeq ($(DATASET),synthetic)
	$(BIN)/superflow-pipeline synth --out $(DATAROOT) --skip-existing
	$(BIN)/superflow-pipeline run --dataset synthetic --dataroot $(DATAROOT) --version v1.0-trainval --out $(OUT) $(ARGS)
else
	$(BIN)/superflow-pipeline run --dataset $(DATASET) --dataroot $(DATAROOT) --version $(VERSION) --out $(OUT) $(ARGS)
endif

clean:
	rm -rf $(VENV) data/demo
