# AnyAct. A new user needs two commands: `make demo` and `make test`.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
SHARED ?= ../shared
DATA := data
# Nothing is ever fetched from a model hub: the MiniLM weights ship inside a PyPI package.
export HF_HUB_OFFLINE := 1

.PHONY: demo test data bench clean-data

# Runtime environment (numpy + onnxruntime + opencv) and the server's ASGI stack (the [server] extra).
$(VENV)/.runtime: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[server]'
	touch $@

# Full environment: torch (CPU build, pinned) first so nothing pulls a CUDA build, then extras.
$(VENV)/.full: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[train,test,server]'
	touch $@ $(VENV)/.runtime

demo: $(VENV)/.runtime
	$(PY) -m anyact_runtime.cli demo -o demo_out

$(DATA)/processed/manifest.json: $(VENV)/.full training/anyact_training/data/build.py training/anyact_training/data/captions.py training/anyact_training/data/mocap_readers.py training/anyact_training/data/retarget.py runtime/anyact_runtime/motion/features.py runtime/anyact_runtime/motion/motion.py runtime/anyact_runtime/motion/bvh.py runtime/anyact_runtime/motion/rotations.py
	$(PY) -m anyact_training.data.build --shared $(SHARED) --out $(DATA)

data: $(DATA)/processed/manifest.json

# HDM05 retargeted onto our skeleton, for evaluation only (never mixed into training)
.PHONY: ood-data
ood-data: $(DATA)/ood/hdm05/index.json
$(DATA)/ood/hdm05/index.json: $(VENV)/.full training/anyact_training/data/ood_data.py training/anyact_training/data/mocap_readers.py training/anyact_training/data/asf_amc.py training/anyact_training/data/retarget.py runtime/anyact_runtime/motion/rotations.py
	$(PY) -m anyact_training.data.ood_data --shared $(SHARED) --out $(DATA)

test: $(VENV)/.full data render-deps browser-deps
	PYOPENGL_PLATFORM=osmesa $(PY) -m pytest -q

clean-data:
	rm -rf $(DATA)

# ---- base generator (issue 3) ----------------------------------------------------------
.PHONY: train-tokenizer tokens train-mask train-residual train-length train-base export eval-base

train-tokenizer: $(VENV)/.full data
	$(PY) -m anyact_training.stages.train_tokenizer --out runs/tokenizer --steps 4500

tokens: $(VENV)/.full data
	HF_HUB_OFFLINE=1 $(PY) -m anyact_training.data.tokens --tokenizer runs/tokenizer/best.pt --out $(DATA)/tokens

train-mask: $(VENV)/.full
	$(PY) -m anyact_training.stages.train_generator --stage mask --steps 3000

train-residual: $(VENV)/.full
	$(PY) -m anyact_training.stages.train_generator --stage residual --steps 3000

train-length: $(VENV)/.full
	$(PY) -m anyact_training.stages.train_generator --stage length --steps 1500

train-base: train-tokenizer tokens train-mask train-residual train-length

export: $(VENV)/.full
	$(PY) -m anyact_export.generator --runs runs --data $(DATA)/processed --out models/base

runs/evaluator/best.pt: | $(VENV)/.full
	$(PY) -m anyact_training.models.evaluator train --out runs/evaluator --steps 1500

eval-base: $(VENV)/.full data runs/evaluator/best.pt
	HF_HUB_OFFLINE=1 $(PY) -m anyact_training.models.evaluator eval-base --json results/base_eval.json

bench: $(VENV)/.full
	$(PY) -m anyact_export.bench --json results/bench_base.json
	$(PY) -m anyact_export.bench_vfe --seconds 10 --threads 2
	PYOPENGL_PLATFORM=osmesa $(PY) -m anyact_export.bench_e2e --seconds 10 --json results/bench_e2e.json
	$(PY) -m anyact_export.bench_reanchor --shared $(SHARED) --json results/bench_reanchor.json
	$(PY) -m anyact_export.bench_heads --shared $(SHARED) --json results/bench_heads.json
	$(PY) -m anyact_runtime.server.bench --jobs 10 --json results/bench_server.json
	$(PY) -m anyact_runtime.server.bench --hostile --json results/bench_server_hostile.json
	$(PY) -m anyact_runtime.server.bench --batch --jobs 20 --json results/bench_batch.json
	PYOPENGL_PLATFORM=osmesa $(PY) -m anyact_runtime.server.bench --preview-memory --jobs 8 --json results/bench_preview_memory.json

# ---- motion condition learning (issues 4 and 10) ---------------------------------------------
# The base generator is frozen and shipped (models/base); its torch modules are recovered exactly
# from the graphs (anyact_training/models/recover.py), so these targets need no runs/ from earlier sessions.
# encoder: a tokenizer encoder trained against the shipped decoder + codebooks, so that new motion
# (CMU, procedural families, augmented copies) gets the frozen base's tokens.
# adapter-data: base tokens + conditions for every source, 2 augmented copies per train take.
.PHONY: encoder tune-decoder adapter-data condition-data train-adapter1 train-adapter2 train-ablations export-condition eval eval-neutral

ADAPTER1_STEPS ?= 600
ADAPTER2_STEPS ?= 600
ADAPTER_THREADS ?= 1
encoder: $(VENV)/.full data
	$(PY) -m anyact_training.stages.train_tokenizer --frozen-decoder models/base/decoder.onnx --out runs/encoder --steps 3000 --batch 64 --lr 4e-4 --eval-takes 60 --threads 1

# tune-decoder: encoder + decoder fine-tuned on the data + the procedural families, codebooks fixed
# (the base's tokens keep their meaning; the decoder learns poses the data never had), then
# `python -m anyact_export.decoder` re-exports models/base/decoder.onnx.
tune-decoder: $(VENV)/.full data
	$(PY) -m anyact_training.stages.train_tokenizer --frozen-decoder models/base/decoder.onnx --tune-decoder --init-encoder runs/encoder/best.pt --synthetic 40 --out runs/tokenizer_ft --steps 2000 --batch 64 --lr 2e-4 --eval-takes 60 --threads 1
	$(PY) -m anyact_export.decoder --tokenizer runs/tokenizer_ft/best.pt --out models/base

# its tokens must be the frozen base's own: the encoder of `make encoder` (results/token_dialect.md)
runs/encoder/best.pt:
	$(MAKE) encoder

adapter-data: $(VENV)/.full data runs/encoder/best.pt
	$(PY) -m anyact_training.data.adapter_data --data $(DATA)/processed --encoder runs/encoder/best.pt --out $(DATA)/adapter

# tune-base (session 9): the frozen base's mask and residual transformers fine-tuned on adapter-data's
# union (Bandai, CMU, the procedural families, augmented copies; base-dialect tokens), ~37 min each on
# one core (run side by side), then a models folder with them: runs/models_union (ANYACT_MODELS=...).
# A cue graph for it: stage 2 with --base runs/models_union/base/mask_transformer.onnx, then
# anyact_export.adapter --base ... --out runs/models_union/condition.
BASE_TUNE_STEPS ?= 2000
.PHONY: tune-base
tune-base: $(VENV)/.full
	$(PY) -m anyact_training.stages.train_generator --stage mask --tokens $(DATA)/adapter --init models/base/mask_transformer.onnx --out runs/mask_union --lr 1e-4 --steps $(BASE_TUNE_STEPS) --threads 1 --seed 9
	$(PY) -m anyact_training.stages.train_generator --stage residual --tokens $(DATA)/adapter --init models/base/residual_transformer.onnx --out runs/residual_union --lr 1e-4 --steps $(BASE_TUNE_STEPS) --threads 1 --seed 9
	$(PY) -m anyact_export.base_update --mask runs/mask_union/best.pt --residual runs/residual_union/best.pt --out runs/models_union

# the session-2 layout (Bandai only, separate token and condition caches), kept for its tests
condition-data: $(VENV)/.full data
	$(PY) -m anyact_training.data.condition_data --data $(DATA)/processed --out $(DATA)/condition

train-adapter1: $(VENV)/.full
	$(PY) -m anyact_training.stages.train_adapters --stage 1 --steps $(ADAPTER1_STEPS) --threads $(ADAPTER_THREADS) --init-cue models/condition/mask_transformer_cue.onnx

# leave-content-out (eval-ood part ii): stage 2 without the wave group and without augmented copies,
# and the matched control (same data minus nothing), both from runs/adapter1; ~25 min each here
.PHONY: train-loco
train-loco: $(VENV)/.full
	$(PY) -m anyact_training.stages.train_adapters --stage 2 --steps 400 --stage1 runs/adapter1 --threads 1 --exclude-content wave --out runs/adapter2_loco_wave
	$(PY) -m anyact_training.stages.train_adapters --stage 2 --steps 400 --stage1 runs/adapter1 --threads 1 --exclude-content none --out runs/adapter2_loco_control
	$(PY) -m anyact_export.adapter --base models/base/mask_transformer.onnx --adapter runs/adapter2_loco_wave/best.pt --out runs/export_loco_wave
	$(PY) -m anyact_export.adapter --base models/base/mask_transformer.onnx --adapter runs/adapter2_loco_control/best.pt --out runs/export_loco_control

train-adapter2: $(VENV)/.full
	$(PY) -m anyact_training.stages.train_adapters --stage 2 --steps $(ADAPTER2_STEPS) --threads $(ADAPTER_THREADS) --init-cue models/condition/mask_transformer_cue.onnx

# Ablation protocol (sized for 2 cores): every ablation is a short stage 2 (ABL_STEPS) from the
# one shared stage-1 run; (b') is the full method under the same protocol, so (c)-(f) compare to it.
# (d) and (e) therefore drop 3D-GA / L_O in stage 2 only (see results/condition.md).
ABL_STEPS ?= 400
ABL = $(PY) -m anyact_training.stages.train_adapters --stage 2 --steps $(ABL_STEPS) --stage1 runs/adapter1 --threads 1
train-ablations: $(VENV)/.full
	$(ABL) --out runs/adapter2_short
	$(ABL) --ablation no_l3d
	$(ABL) --ablation no_ga
	$(ABL) --ablation no_lo
	$(ABL) --ablation ga_frozen

export-condition: $(VENV)/.full
	$(PY) -m anyact_export.adapter --base models/base/mask_transformer.onnx --adapter runs/adapter2/best.pt --out models/condition

eval: $(VENV)/.full data
	$(PY) -m anyact_training.eval.condition --takes 100 --out results/condition.md
	$(PY) -m anyact_training.eval.condition --takes 100 --prompt neutral --methods b0,b --out results/condition_neutral.md
	$(PY) -m anyact_training.eval.condition --takes 100 --methods b0 --refine 1.0 --cleanup 0.75 --out results/condition_refine.md
	$(PY) -m anyact_training.eval.condition --takes 100 --methods b0 --prompt neutral --refine 1.0 --cleanup 0.75 --out results/condition_neutral_refine.md

# ---- path B of the video feature extractor: synthetic renders -> keypoint heads -> ONNX ------
.PHONY: render-deps browser-deps vfe-data train-vfe export-vfe eval-vfe demo-clip

# the shipped demo input (examples/demo_kangaroo.*), rendered by our own code
demo-clip: $(VENV)/.full render-deps
	PYOPENGL_PLATFORM=osmesa $(PY) -m anyact_training.synth.demo_clip --out examples

# the browser test drives Debian's chromium headless through chromedriver
browser-deps:
	@command -v chromium >/dev/null && command -v chromedriver >/dev/null || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then DEBIAN_FRONTEND=noninteractive apt-get install -y chromium chromium-driver >/dev/null; \
	  else echo "missing chromium/chromedriver: install the Debian packages chromium and chromium-driver"; exit 1; fi; }

# pyrender renders offscreen through OSMesa (Debian libosmesa6); installed here when possible
render-deps:
	@ldconfig -p | grep -q libOSMesa || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then DEBIAN_FRONTEND=noninteractive apt-get install -y libosmesa6 >/dev/null; \
	  else echo "missing libOSMesa: install the Debian package libosmesa6 (apt-get install libosmesa6)"; exit 1; fi; }

vfe-data: $(VENV)/.full data render-deps
	PYOPENGL_PLATFORM=osmesa $(PY) -m anyact_training.synth.keypoints --processed $(DATA)/processed --out $(DATA)/vfe

train-vfe: $(VENV)/.full
	$(PY) -m anyact_training.stages.train_keypoints --kind human & p=$$!; $(PY) -m anyact_training.stages.train_keypoints --kind animal && wait $$p

# the human head; the shipped animal head is the BlazePose-feature one (export-vfe-bp below): `--kinds
# human animal` would put the from-scratch animal head (issue 5's, still trained by train-vfe) back
export-vfe: $(VENV)/.full render-deps
	$(PY) -m anyact_export.vfe --runs runs --out models/vfe --kinds human
	$(PY) -m anyact_training.synth.framing --kind human --card models/vfe/human.json -n 1000

# issue 11 §5: the animal head on frozen BlazePose-lite features (train_keypoints_bp.py): 256-px
# renders (two animal seeds, human negatives), backbone features once, the head, one graph + card
BP_RUN ?= runs/keypoints_animal_bp16k_bys
# share of the animal renders drawn to get a person pasted beside them (synth/bystanders.py): 0.5 is
# the shipped head's data (session 14); 0 gives session 12's head (BP_RUN=runs/keypoints_animal_bp16k)
BYSTANDERS ?= 0.5
BP_OUT ?= models/vfe
.PHONY: vfe-bp-data train-vfe-bp export-vfe-bp
vfe-bp-data: $(VENV)/.full data render-deps
	PYOPENGL_PLATFORM=osmesa $(PY) -m anyact_training.synth.keypoints --processed $(DATA)/processed --out $(DATA)/vfe_animal256 --size 256 --kinds animal --train 8000 --val 600
	PYOPENGL_PLATFORM=osmesa $(PY) -m anyact_training.synth.keypoints --processed $(DATA)/processed --out $(DATA)/vfe_animal256 --size 256 --kinds human --train 2000 --val 200
	PYOPENGL_PLATFORM=osmesa $(PY) -m anyact_training.synth.keypoints --processed $(DATA)/processed --out $(DATA)/vfe_animal256_s1 --size 256 --kinds animal --train 8000 --val 0 --seed 1
	$(PY) -m anyact_training.stages.train_keypoints_bp features --data $(DATA)/vfe_animal256 --out $(DATA)/vfe_bp --bystanders $(BYSTANDERS)
	$(PY) -m anyact_training.stages.train_keypoints_bp features --data $(DATA)/vfe_animal256_s1 --out $(DATA)/vfe_bp_s1 --kinds animal --seed 1 \
	  --bystanders $(BYSTANDERS) --bystander-source $(DATA)/vfe_animal256

train-vfe-bp: $(VENV)/.full
	$(PY) -m anyact_training.stages.train_keypoints_bp train --kind animal --features $(DATA)/vfe_bp --extra $(DATA)/vfe_bp_s1 --out $(BP_RUN) --steps 2000 --threads 1

export-vfe-bp: $(VENV)/.full render-deps
	$(PY) -m anyact_export.vfe_bp --run $(BP_RUN) --out $(BP_OUT)
	$(PY) -m anyact_training.synth.framing --kind animal --card $(BP_OUT)/animal.json -n 1000

# issue 11 §5, session 13: do people pasted beside the animals (synth/bystanders.py) keep the
# animal head off the owner? The same 3000 animal renders (+1000 human negatives) with and without
# a person beside half of them, 1000 steps each, then the head over the four animal clips
BYS ?= $(DATA)/vfe_bys
.PHONY: vfe-bp-bystander-ab
vfe-bp-bystander-ab: $(VENV)/.full data render-deps
	PYOPENGL_PLATFORM=osmesa $(PY) -m anyact_training.synth.keypoints --processed $(DATA)/processed --out $(BYS) --size 256 --kinds animal --train 3000 --val 300
	PYOPENGL_PLATFORM=osmesa $(PY) -m anyact_training.synth.keypoints --processed $(DATA)/processed --out $(BYS) --size 256 --kinds human --train 1000 --val 100
	$(PY) -m anyact_training.stages.train_keypoints_bp features --data $(BYS) --out $(BYS)_fA --threads 1
	$(PY) -m anyact_training.stages.train_keypoints_bp features --data $(BYS) --out $(BYS)_fB --kinds animal --bystanders 0.5 --threads 1
	for f in $(BYS)_fA/human_*; do ln -sf $$(realpath $$f) $(BYS)_fB/; done
	for x in A B; do \
	  $(PY) -m anyact_training.stages.train_keypoints_bp train --kind animal --features $(BYS)_f$$x --out runs/bp_bys_$$x --steps 1000 --threads 1 && \
	  $(PY) -m anyact_export.vfe_bp --run runs/bp_bys_$$x --out runs/bp_bys_$$x/vfe && \
	  $(PY) -m anyact_training.synth.framing --kind animal --card runs/bp_bys_$$x/vfe/animal.json -n 1000 || exit 1; done
	$(PY) -m anyact_export.eval_head_boxcrop --whole-clip --flip-test both --shared $(SHARED) --models runs/bp_bys_A runs/bp_bys_B models

eval-vfe: $(VENV)/.full
	$(PY) -m anyact_training.eval.vfe --shared $(SHARED) --out results/vfe.md
	$(PY) -m anyact_export.eval_vfe --shared $(SHARED) --out results/vfe_real.md

# ---- issue 11: real-footage reference set (examples/reference) and the pretrained human model ----
# eval-vfe-real: tracking (frame-0 keypoints, keyframes every 1 s), each head, BlazePose and the router
# against the by-eye reference set -> results/vfe_real.md (runtime code only).
# blazepose: npm pack @mediapipe/pose -> tf2onnx --tflite -> models/vfe/blazepose.onnx + .json. The
# converter needs tensorflow-cpu + tf2onnx (+ ai-edge-litert for the parity check), the [blazepose]
# extra; they live in their own environment $(TFENV) so the project's .venv never holds tensorflow.
.PHONY: eval-vfe-real eval-real-motion blazepose
TFENV ?= build/tfenv
eval-vfe-real: $(VENV)/.runtime
	$(PY) -m anyact_export.eval_vfe --shared $(SHARED) --out results/vfe_real.md

# eval-real-motion: the whole product on the real clips (frame-0 keypoints, keyframes every 1 s;
# re-anchoring on), the generated motions scored against the by-eye reference -> results/real_motion.md
eval-real-motion: $(VENV)/.runtime
	$(PY) -m anyact_export.eval_real_motion --shared $(SHARED) --seeds 3 --out results/real_motion.md --json results/real_motion.json

$(TFENV)/.ok:
	test -x $(TFENV)/bin/python || $(PYTHON) -m venv $(TFENV)
	$(TFENV)/bin/python -m pip install -q tensorflow-cpu==2.22.0 tf2onnx==1.17.0 ai-edge-litert==2.4.1 onnx onnxruntime opencv-contrib-python-headless
	touch $@

blazepose: $(TFENV)/.ok
	PYTHONPATH=runtime:export $(TFENV)/bin/python -m anyact_export.blazepose --out models/vfe

# ---- out-of-distribution cues (issue 10 §4): HDM05 cut actions, leave-content-out, authored cues --
# `ood-data` (data/ood/hdm05, anyact_training.data.ood_data) comes with the HDM05 reader.
# Name the run's column with OOD_LABEL; OOD_ARGS passes e.g. --graph PATH --candidates K
# --graph-loco PATH --loco-content wave, --refine 1.0 (the cue-fit post-process, which generate()
# applies by default with a cue; eval-ood measures the learned result unless it is given).
# Earlier labels in results/condition_ood.json are kept.
# leave-content-out (part ii): make train-loco, then `python -m anyact_training.eval.ood --out
# results/condition_ood_loco.md --parts loco --graph-loco runs/export_loco_wave --label ...` (and the control).
.PHONY: eval-ood
OOD_LABEL ?= shipped-2026-12
OOD_ARGS ?=
eval-ood: $(VENV)/.runtime ood-data
	$(PY) -m anyact_training.eval.ood --out results/condition_ood.md --label "$(OOD_LABEL)" $(OOD_ARGS)

# ---- compact weight storage (issue 12): run after any export (export, export-condition, export-vfe) ----
# Each graph is stored as fp16 (else fp16 + an int8 correction), compute fp32, only where its parity
# check passes (anyact_export/compact.py); its card records the outcome. Graphs already compact, or
# recorded as failing, are skipped. One graph: python -m anyact_export.compact PATH.onnx
# (The text encoder is left out: its weights are int8 already and the rest would save 0.4 MB.)
.PHONY: compact-models
compact-models: $(VENV)/.full
	$(PY) -m anyact_export.compact models/vfe/*.onnx models/base/*.onnx models/condition/*.onnx
