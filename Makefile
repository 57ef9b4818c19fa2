# pickpoint: two-command quickstart. `make demo` and `make test` create .venv when it is missing.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench lint venv clean default-model

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/pickpoint demo

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python -m benchmarks

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

# Retrain the shipped default model exactly as docs/model-card.md records (CPU: about an hour).
default-model: $(STAMP)
	$(BIN)/pickpoint synth --out datasets/synth-s0 --n 700 --seed 0 --size 640x480 --split 8:1:1
	$(BIN)/pickpoint train --model starbl-yolo --data datasets/synth-s0/data.yaml --epochs 30 \
	    --imgsz 256 --batch 16 --workers 2 --lr0 0.01 --seed 0 --project $(CURDIR)/runs/train \
	    --name default-s0 --set close_mosaic=8 --set exist_ok=True
	mkdir -p src/pickpoint/weights
	cp runs/train/default-s0/weights/best.pt src/pickpoint/weights/starbl-yolo-synth.pt
	$(BIN)/python scripts/model_card.py src/pickpoint/weights/starbl-yolo-synth.pt

clean:
	rm -rf $(VENV) runs build *.egg-info src/*.egg-info
