"""The scale room's imports (DESIGN.md, Rooms; docs/scale.md) and its detect options."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

import pickpoint
from pickpoint.cli import main
from pickpoint.errors import ConfigError
from pickpoint.scale import run_from_args
from tests._imports import pickpoint_imports

#: the pipeline's public API, rgbd and the package-root helpers
ALLOWED = {"pickpoint.pipeline", "pickpoint.rgbd", "pickpoint.errors", "pickpoint.files",
           "pickpoint.progress", "pickpoint.scale"}  # fmt: skip


def test_scale_imports_pipeline_and_rgbd_only_and_only_the_cli_imports_it():
    root = Path(pickpoint.__file__).parent
    files = sorted((root / "scale").glob("*.py"))
    assert len(files) >= 5
    for path in files:
        for name in pickpoint_imports(path):
            assert ".".join(name.split(".")[:2]) in ALLOWED, f"{path.name} imports {name}"
            assert not name.startswith("pickpoint.pipeline._"), f"{path.name} imports {name}"
    for path in root.rglob("*.py"):
        if "scale" in path.relative_to(root).parts[:1]:
            continue
        importers = [n for n in pickpoint_imports(path) if n.startswith("pickpoint.scale")]
        allowed = path.name == "cli.py" or path.relative_to(root).as_posix() == (
            "pipeline/commands.py"
        )  # where the integrator wires --engine ray
        assert not importers or allowed, f"{path.relative_to(root)} imports {importers}"


def _detect_parser() -> argparse.ArgumentParser:
    from pickpoint.pipeline.commands import register

    top = argparse.ArgumentParser(prog="pickpoint")
    register(top.add_subparsers(dest="cmd"))
    return top  # register() adds the engine options itself


def test_engine_options_parse_and_local_only_options_are_refused(tmp_path):
    top = _detect_parser()
    args = top.parse_args(["detect", "frames", "--out", str(tmp_path / "o"), "--engine", "ray",
                           "--workers", "2", "--batch-size", "8", "--format", "jsonl",
                           "--ray-address", "auto"])  # fmt: skip
    assert (args.engine, args.workers, args.batch_size, args.output_format, args.ray_address,
            args.overwrite) == ("ray", 2, 8, "jsonl", "auto", False)  # fmt: skip
    assert top.parse_args(["detect", "x", "--out", "o"]).engine == "local"
    args = top.parse_args(["detect", "x.mcap", "--out", "o", "--engine", "ray",
                           "--write-bag", "o.mcap"])  # fmt: skip
    with pytest.raises(ConfigError, match="--write-bag goes with --engine local"):
        run_from_args(args)
    args = top.parse_args(["detect", "x.mcap", "--out", "o", "--engine", "ray"])
    with pytest.raises(ConfigError, match=r"x.mcap: recordings and cameras .* --engine local"):
        run_from_args(args)


def test_ray_options_with_the_local_engine_are_refused(tmp_path, capsys):
    code = main(["detect", str(tmp_path), "--out", str(tmp_path / "o"), "--workers", "2",
                 "--format", "jsonl"])  # fmt: skip
    assert code != 0
    assert "--workers, --format: only with --engine ray" in capsys.readouterr().err
