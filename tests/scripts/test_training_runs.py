"""scripts/_training_runs.py: what the model-card scripts read about the run behind a model."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


@pytest.fixture(scope="module")
def runs():
    sys.path.insert(0, str(SCRIPTS))
    try:
        import _training_runs

        yield _training_runs
    finally:
        sys.path.remove(str(SCRIPTS))


def test_run_folder_gives_args_text_and_last_row_stripped(tmp_path, runs):
    (tmp_path / "args.yaml").write_text("epochs: 30\nimgsz: 256\n")
    (tmp_path / "results.csv").write_text(
        "  epoch,  metrics/mAP50(B)\n  1,  0.5\n  2,  0.75\n"
    )  # Ultralytics pads its columns
    text, last = runs.training_record(tmp_path, tmp_path / "absent.pt")
    assert text == "epochs: 30\nimgsz: 256\n"
    assert last == {"epoch": "2", "metrics/mAP50(B)": "0.75"}


def test_without_the_run_folder_the_checkpoint_keeps_both(tmp_path, runs):
    torch = pytest.importorskip("torch")
    ckpt = tmp_path / "m.pt"
    torch.save({"model": torch.nn.Linear(1, 1), "train_args": {"epochs": 18, "imgsz": 320},
                "train_results": {"epoch": [1, 2, 3], "metrics/mAP50(B)": [0.1, 0.2, 0.9]}},
               ckpt)  # fmt: skip
    text, last = runs.training_record(tmp_path / "gone", ckpt)
    assert text == "epochs: 18\nimgsz: 320\n"
    assert last == {"epoch": 3, "metrics/mAP50(B)": 0.9}


def test_neither_gives_not_available(tmp_path, runs):
    torch = pytest.importorskip("torch")
    torch.save({"model": torch.nn.Linear(1, 1)}, tmp_path / "bare.pt")
    assert runs.training_record(tmp_path / "gone", tmp_path / "bare.pt") == ("(n/a)", {})
