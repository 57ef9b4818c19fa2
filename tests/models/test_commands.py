"""`pickpoint train/val/predict/export/models` argument handling (cheap paths only)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from pickpoint.cli import build_parser, main
from pickpoint.errors import ConfigError
from pickpoint.models.commands import parse_sets


def test_subcommands_are_registered():
    help_text = build_parser().format_help()
    for cmd in ("train", "val", "predict", "export", "models"):
        assert cmd in help_text


def test_registration_does_not_import_torch():
    code = "import sys; import pickpoint.cli as c; c.build_parser(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "False", out.stderr


def test_parse_sets():
    assert parse_sets(["lr0=0.02", "cos_lr=True", "name=run a"]) == {
        "lr0": 0.02,
        "cos_lr": True,
        "name": "run a",
    }
    with pytest.raises(ConfigError, match="key=value"):
        parse_sets(["lr0"])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--model", "starbl-yolo", "--data", "missing.yaml"], "data config missing.yaml"),
        (["val", "--model", "starbl-yolo", "--data", "missing.yaml"], "does not exist"),
        (["predict", "--model", "starbl-yolo", "--source", "no/such/dir"], "prediction source"),
        (["export", "--model", "nope-net"], "unknown model 'nope-net'"),
        (["export", "--model", "missing.pt"], "never downloads"),
    ],
)
def test_bad_input_exits_2_with_a_message(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_models_table_lists_every_packaged_model(monkeypatch, tmp_path):
    from pickpoint.models import complexity
    from pickpoint.models.factory import MODELS

    fake = [complexity.Complexity(n, 3_000_000, 8.0, 2_990_000, 7.9, 4, "n") for n in MODELS]
    monkeypatch.setattr(complexity, "measure_all", lambda imgsz=640: fake)  # counts: test_configs
    out = tmp_path / "models.md"
    assert main(["models", "--write", str(out)]) == 0
    text = out.read_text()
    for name in MODELS:
        assert f"| `{name}` |" in text
    assert "| 2.721 | +9.89 % |" in text  # paper figure of starbl-yolo and the fused delta
    assert "seed 000 Table 1 row +D+S+C" in text
