# Two commands on a fresh machine:  `make demo` (main job on the built-in default) and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= demo_out
DEVKIT_VENV ?= .venv-devkit
AV2_VENV ?= .venv-av2
PY123D_VENV ?= .venv-py123d
TRL_VENV ?= .venv-trl

.PHONY: install devkit av2-oracle py123d-oracle trainers demo test test-fast lint format docs bench bench-features bench-shards bench-waymo bench-wod-e2e bench-model bench-scale bench-closed-loop bench-score-workers bench-reader-steps bench-tables bench-stages bench-keyframes bench-export bench-remote bench-source-hashes bench-map-vectors bench-epdms bench-av2 bench-py123d clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	# The CPU build first: a bare `torch` requirement would pull a CUDA build of several GB.
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e '.[dev,ray]'
	touch $@

install: $(VENV)/.installed

# The official nuscenes-devkit for the conformance test, in its own venv (it pins numpy<2).
$(DEVKIT_VENV)/.installed: tests/devkit/requirements.txt
	$(PYTHON) -m venv $(DEVKIT_VENV)
	$(DEVKIT_VENV)/bin/python -m pip install --upgrade pip
	$(DEVKIT_VENV)/bin/python -m pip install --no-deps nuscenes-devkit==1.2.0
	$(DEVKIT_VENV)/bin/python -m pip install -r tests/devkit/requirements.txt
	touch $@

devkit: $(DEVKIT_VENV)/.installed

# The official av2 package for the Argoverse 2 checks on real log files, in its own venv
# (it pulls torch, numba, kornia and polars; the CPU torch goes first, as for ours).
$(AV2_VENV)/.installed: tests/av2/requirements.txt
	$(PYTHON) -m venv $(AV2_VENV)
	$(AV2_VENV)/bin/python -m pip install --upgrade pip
	$(AV2_VENV)/bin/python -m pip install torch==2.13.0
	$(AV2_VENV)/bin/python -m pip install -r tests/av2/requirements.txt
	touch $@

av2-oracle: $(AV2_VENV)/.installed

# py123d and its own nuScenes converter for the cross-check of the py123d source, in its
# own venv (nuscenes-devkit pins numpy<2; pyarrow 25.0.1 is the newest that imports with it).
$(PY123D_VENV)/.installed: tests/py123d/requirements.txt
	$(PYTHON) -m venv $(PY123D_VENV)
	$(PY123D_VENV)/bin/python -m pip install --upgrade pip
	$(PY123D_VENV)/bin/python -m pip install -r tests/py123d/requirements.txt
	touch $@

py123d-oracle: $(PY123D_VENV)/.installed

# TRL's SFTTrainer (transformers, datasets, accelerate) for the export's trainer check, in
# its own venv; the CPU torch first, as for ours.
$(TRL_VENV)/.installed: tests/trainers/requirements.txt
	$(PYTHON) -m venv $(TRL_VENV)
	$(TRL_VENV)/bin/python -m pip install --upgrade pip
	$(TRL_VENV)/bin/python -m pip install torch==2.13.0
	$(TRL_VENV)/bin/python -m pip install -r tests/trainers/requirements.txt
	touch $@

trainers: $(TRL_VENV)/.installed

# The main job on the built-in default: drive the synthetic town (2 scenes, nuScenes
# layout), convert it to token-ready shards and validate them, train the tiny NovaDrive
# for 100 steps (a pipeline check, not a driver), and score it in closed loop next to
# the expert, the baselines and the packed trained models (models/tiny320, and
# models/reader320 with its red-light hold) in the same 2 episodes. Two episodes decide
# nothing: the held-out test of 100 is in docs/scoring.md. A rerun resumes the build and
# the training; scoring runs again.
DEMO_RUN := $(OUT)/pipeline-check-100-steps
demo: install
	$(VENV)/bin/nova-data build-shards --out $(OUT)/shards
	$(VENV)/bin/nova-data validate $(OUT)/shards
	$(VENV)/bin/nova-data train --data $(OUT)/shards --out $(DEMO_RUN) --preset tiny --steps 100 --batch-size 16 --lr 1e-3 --resume
	$(VENV)/bin/nova-data score --town --episodes 2 --workers 2 --out $(OUT)/score \
		--checkpoint $(DEMO_RUN) --checkpoint models/tiny320 --checkpoint models/reader320 --light-hold --hold-only
	@echo "demo: shards in $(OUT)/shards, the 100-step run in $(DEMO_RUN), Table I in $(OUT)/score/table1.md"
	@echo "demo: 'model (pipeline-check-100-steps)' is 100 training steps; 'model (tiny320)' and 'model (reader320) + red-light hold' are the packed trained runs (models/README.md); two episodes decide nothing: the held-out test of 100 is in docs/scoring.md"

test: install devkit av2-oracle py123d-oracle trainers
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	# pytest exits 5 when it collects nothing: a test run that ran no test is a failure.
	NOVA_DEVKIT_PYTHON=$(abspath $(DEVKIT_VENV))/bin/python NOVA_AV2_PYTHON=$(abspath $(AV2_VENV))/bin/python \
	NOVA_PY123D_PYTHON=$(abspath $(PY123D_VENV))/bin/python NOVA_TRL_PYTHON=$(abspath $(TRL_VENV))/bin/python \
	$(PY) -m pytest $(PYTEST_ARGS); status=$$?; \
	if [ $$status -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; \
	exit $$status

# The development loop: the same suite without the tests marked slow (generated
# datasets, subprocesses, fuzzing); CI and `make test` run everything.
test-fast: install devkit av2-oracle py123d-oracle trainers
	NOVA_DEVKIT_PYTHON=$(abspath $(DEVKIT_VENV))/bin/python NOVA_AV2_PYTHON=$(abspath $(AV2_VENV))/bin/python \
	NOVA_PY123D_PYTHON=$(abspath $(PY123D_VENV))/bin/python NOVA_TRL_PYTHON=$(abspath $(TRL_VENV))/bin/python \
	$(PY) -m pytest -m "not slow" $(PYTEST_ARGS); status=$$?; \
	if [ $$status -eq 5 ]; then echo "make test-fast: pytest collected no tests" >&2; exit 1; fi; \
	exit $$status

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: install
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

docs: install
	$(PY) tools/gen_record_doc.py

bench: install
	$(PY) benchmarks/bench_synth.py

bench-shards: install
	$(PY) benchmarks/bench_shards.py

bench-model: install
	$(PY) benchmarks/bench_model.py

bench-closed-loop: install
	$(PY) benchmarks/bench_closed_loop.py $(if $(RUN),--run $(RUN))

bench-score-workers: install
	$(PY) benchmarks/bench_score_workers.py $(if $(RUN),--run $(RUN))

# DATA: town shards; INIT: a checkpoint of the recipe's options without a light head.
bench-reader-steps: install
	$(PY) benchmarks/bench_reader_steps.py --data $(DATA) --init $(INIT)

bench-scale: install
	$(PY) benchmarks/bench_scale.py

bench-stages: install
	$(PY) benchmarks/bench_stages.py

bench-remote: install
	$(PY) benchmarks/bench_remote.py

bench-source-hashes: install
	$(PY) benchmarks/bench_source_hashes.py

bench-map-vectors: install
	$(PY) benchmarks/bench_map_vectors.py

bench-epdms: install
	$(PY) benchmarks/bench_epdms.py

bench-export: install
	$(PY) benchmarks/bench_export.py

bench-keyframes: install devkit
	$(PY) benchmarks/bench_keyframes.py --devkit-python $(abspath $(DEVKIT_VENV))/bin/python

# FRACTION: of nuScenes v1.0-trainval's table rows (1.0 writes ~2.6 GB of JSON).
bench-tables: install devkit
	NOVA_DEVKIT_PYTHON=$(abspath $(DEVKIT_VENV))/bin/python $(PY) benchmarks/bench_nuscenes_tables.py $(if $(FRACTION),--fraction $(FRACTION))

bench-waymo: install
	$(PY) benchmarks/bench_waymo.py

bench-wod-e2e: install
	$(PY) benchmarks/bench_wod_e2e.py

bench-av2: install
	$(PY) benchmarks/bench_av2.py

bench-py123d: install py123d-oracle
	$(PY) benchmarks/bench_py123d.py --py123d-python $(abspath $(PY123D_VENV))/bin/python

bench-features: install devkit
	$(PY) benchmarks/bench_features.py

clean:
	rm -rf $(VENV) $(DEVKIT_VENV) $(AV2_VENV) $(PY123D_VENV) $(TRL_VENV) $(OUT) .pytest_cache
