# pickpoint: two-command quickstart. `make demo` and `make test` create .venv when it is missing.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench lint venv system-deps clean default-model ctd-model tmppd-model scm-model

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP) system-deps

# Debian packages the tests need: Chromium for the operator page's browser test
# (tests/serve/test_page_browser.py; Playwright's own browser download is never used) and OSMesa
# for MuJoCo's offscreen pictures (pickpoint.robot.sim.strip). Idempotent: installs only what is
# missing (as root, or through sudo).
DEBS := chromium libosmesa6
system-deps:
	@missing=$$(for p in $(DEBS); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then S=$$([ "$$(id -u)" = 0 ] || echo sudo); \
	    $$S apt-get update && $$S env DEBIAN_FRONTEND=noninteractive apt-get install -y $$missing; fi

demo: $(STAMP)
	$(BIN)/pickpoint demo

test: $(STAMP) system-deps
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python -m benchmarks

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

# Retrain the shipped default model exactly as docs/model-card.md records (2-core CPU: about
# 75 min for stages 1-2, 30 for stage 3, 55 for stage 4 at 320 px, 13 for the second look).
DS := datasets/synth-s0
SL_DS := datasets/synth-s12
HR_DS := datasets/synth-s20
default-model: $(STAMP)
	$(BIN)/pickpoint synth --out $(DS) --n 700 --seed 0 --size 640x480 --split 8:1:1 --overwrite
	$(BIN)/pickpoint train --model starbl-yolo --data $(DS)/data.yaml --epochs 30 --imgsz 256 \
	    --batch 16 --workers 2 --lr0 0.01 --seed 0 --project $(CURDIR)/runs/train \
	    --name default-s0 --set close_mosaic=8 --set exist_ok=True
	$(BIN)/pickpoint train --model runs/train/default-s0/weights/best.pt --data $(DS)/data.yaml \
	    --epochs 25 --imgsz 256 --batch 16 --workers 2 --optimizer SGD --lr0 0.005 --seed 0 \
	    --project $(CURDIR)/runs/train --name default-s0-ft --set close_mosaic=12 \
	    --set warmup_epochs=1 --set momentum=0.937 --set weight_decay=0.0005 --set cache=ram \
	    --set exist_ok=True
	$(BIN)/pickpoint train --model runs/train/default-s0-ft/weights/best.pt --data $(DS)/data.yaml \
	    --epochs 30 --imgsz 256 --batch 16 --workers 2 --optimizer SGD --lr0 0.005 --seed 0 \
	    --project $(CURDIR)/runs/train --name default-s0-more --set close_mosaic=12 \
	    --set warmup_epochs=1 --set momentum=0.937 --set weight_decay=0.0005 --set cache=ram \
	    --set exist_ok=True
	$(BIN)/pickpoint synth --out $(HR_DS) --n 2000 --seed 20 --size 640x480 --split 8:1:1 \
	    --overwrite --quiet
	$(BIN)/pickpoint train --model runs/train/default-s0-more/weights/best.pt \
	    --data $(HR_DS)/data.yaml --epochs 18 --imgsz 320 --batch 16 --workers 2 --optimizer SGD \
	    --lr0 0.005 --seed 0 --project $(CURDIR)/runs/train --name default-s20-320 \
	    --set close_mosaic=6 --set warmup_epochs=1 --set momentum=0.937 \
	    --set weight_decay=0.0005 --set cache=ram --set exist_ok=True
	$(BIN)/pickpoint synth --out $(SL_DS) --n 1500 --seed 12 --size 640x480 --split 8:1:1 \
	    --overwrite --quiet
	$(BIN)/pickpoint synth --out datasets/synth-s13 --n 2000 --seed 13 --size 640x480 \
	    --split 8:1:1 --overwrite --quiet
	$(BIN)/pickpoint synth --out datasets/synth-s14 --n 600 --seed 14 --size 640x480 \
	    --split 1:0:0 --overwrite --quiet
	printf '%s\n' 'train: [synth-s12/images/train, synth-s13/images/train, synth-s13/images/val, synth-s13/images/test]' \
	    'val: [synth-s12/images/val, synth-s14/images/train]' 'channels: 4' 'kpt_shape: [1, 3]' \
	    'flip_idx: [0]' 'names: {0: pickable, 1: non-pickable}' 'encoding: bgrd' 'task: pose' \
	    > datasets/second-look.yaml
	mkdir -p src/pickpoint/weights
	$(BIN)/pickpoint second-look --detector runs/train/default-s20-320/weights/best.pt \
	    --data datasets/second-look.yaml --window 64 --epochs 20 --tta flip \
	    --out src/pickpoint/weights/starbl-yolo-synth.pt
	mv src/pickpoint/weights/starbl-yolo-synth.second-look.json \
	    docs/results/starbl-flip-views/second-look.json
	$(BIN)/python scripts/write_starbl_reference.py
	$(BIN)/python scripts/model_card.py src/pickpoint/weights/starbl-yolo-synth.pt \
	    --train-run runs/train/default-s20-320

# Retrain the shipped seed 002 model exactly as docs/model-card-ctd.md records (CPU: about 75 min).
CTD_DS := datasets/fruit-s0
ctd-model: $(STAMP)
	$(BIN)/pickpoint synth --task fruit --encoding ctd --out $(CTD_DS) --n 500 --seed 0 \
	    --size 640x480 --overwrite --quiet
	$(BIN)/pickpoint train --model yolov7-tiny-ctd --data $(CTD_DS)/data.yaml --epochs 40 \
	    --imgsz 320 --batch 8 --workers 2 --seed 0 --project $(CURDIR)/runs/train --name ctd-s0 \
	    --set cache=ram --set close_mosaic=10 --set plots=False --set nbs=8 --set exist_ok=True
	mkdir -p src/pickpoint/weights
	$(BIN)/python scripts/ctd_operating_point.py runs/train/ctd-s0/weights/best.pt \
	    --out src/pickpoint/weights/yolov7-tiny-ctd-synth.pt
	$(BIN)/python scripts/ctd_model_card.py src/pickpoint/weights/yolov7-tiny-ctd-synth.pt \
	    --train-run runs/train/ctd-s0

# Retrain the shipped seed 001 model exactly as docs/model-card-tmppd.md records (CPU: about
# 2 h with other jobs beside it).
TMPPD_DS := datasets/tomato-s0
tmppd-model: $(STAMP)
	$(BIN)/pickpoint synth --task tomato --out $(TMPPD_DS) --n 500 --seed 0 --size 640x480 \
	    --overwrite --quiet
	$(BIN)/pickpoint train --model yolo-tmppd --data $(TMPPD_DS)/data.yaml --epochs 30 \
	    --imgsz 320 --batch 8 --workers 2 --seed 0 --project $(CURDIR)/runs/train \
	    --name tmppd-s0 --set cache=ram --set close_mosaic=8 --set plots=False --set nbs=8 \
	    --set exist_ok=True
	$(BIN)/pickpoint train --model runs/train/tmppd-s0/weights/best.pt \
	    --data $(TMPPD_DS)/data.yaml --epochs 10 --imgsz 320 --batch 8 --workers 2 --seed 0 \
	    --optimizer SGD --lr0 0.002 --project $(CURDIR)/runs/train --name tmppd-s0-ft \
	    --set cache=ram --set close_mosaic=5 --set plots=False --set nbs=8 \
	    --set warmup_epochs=0 --set weight_decay=0.005 --set iou=0.3 --set exist_ok=True
	mkdir -p src/pickpoint/weights
	$(BIN)/python scripts/tmppd_operating_point.py runs/train/tmppd-s0-ft/weights/best.pt \
	    --out src/pickpoint/weights/yolo-tmppd-synth.pt
	$(BIN)/python scripts/tmppd_model_card.py src/pickpoint/weights/yolo-tmppd-synth.pt \
	    --train-run runs/train/tmppd-s0-ft

clean:
	rm -rf $(VENV) runs build *.egg-info src/*.egg-info

# Retrain the shipped seed 003 pair exactly as docs/model-card-scm.md records: the YOLO-SCM
# detector and the DeepLab v3+ branch segmenter (CPU: about 45 + 55 min; here they ran side by side).
SCM_DS := datasets/lychee-s0
scm-model: $(STAMP)
	$(BIN)/pickpoint synth --task lychee --out $(SCM_DS) --n 400 --seed 0 --size 640x480 \
	    --split 8:1:1 --overwrite --quiet
	$(BIN)/pickpoint synth --task lychee --out datasets/lychee-s3 --n 40 --seed 3 \
	    --size 640x480 --split 0:0:1 --overwrite --quiet
	$(BIN)/pickpoint synth --task lychee --out datasets/lychee-s7 --n 100 --seed 7 \
	    --size 640x480 --split 0:0:1 --overwrite --quiet
	$(BIN)/pickpoint train --model yolo-scm --data $(SCM_DS)/data.yaml --epochs 20 --imgsz 320 \
	    --batch 8 --workers 2 --seed 0 --project $(CURDIR)/runs/train --name scm-s0 \
	    --set cache=ram --set close_mosaic=5 --set plots=False --set nbs=8 --set exist_ok=True
	$(BIN)/pickpoint train --model runs/train/scm-s0/weights/best.pt --data $(SCM_DS)/data.yaml \
	    --epochs 6 --imgsz 320 --batch 8 --workers 2 --seed 0 --optimizer SGD --lr0 0.002 \
	    --project $(CURDIR)/runs/train --name scm-s0-ft --set cache=ram --set close_mosaic=3 \
	    --set plots=False --set nbs=8 --set warmup_epochs=0 --set exist_ok=True
	OMP_NUM_THREADS=1 $(BIN)/pickpoint train-seg --data $(SCM_DS)/seg.yaml --model resnet-focal \
	    --epochs 12 --imgsz 640 --crop 320 --scale-min 0.75 --scale-max 1.25 --batch 8 --seed 0 \
	    --project $(CURDIR)/runs/segment --name branch-s0 --exist-ok
	mkdir -p src/pickpoint/weights
	$(BIN)/python -c "from pickpoint.models.segmentation.checkpoint import strip_checkpoint; \
	    strip_checkpoint('runs/segment/branch-s0/weights/best.pt', \
	    'src/pickpoint/weights/scm-branch-synth.pt')"
	$(BIN)/python scripts/scm_operating_point.py runs/train/scm-s0-ft/weights/best.pt \
	    --data datasets/lychee-s3 --out src/pickpoint/weights/yolo-scm-synth.pt
	$(BIN)/python scripts/scm_model_card.py src/pickpoint/weights/yolo-scm-synth.pt \
	    src/pickpoint/weights/scm-branch-synth.pt --data datasets/lychee-s7
