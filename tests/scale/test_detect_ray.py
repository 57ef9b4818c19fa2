"""``pickpoint.scale.detect_ray`` against the local ``pickpoint detect`` path (docs/scale.md).

One local Ray for the module (2 CPUs, no dashboard, worker logs kept off the driver) and two Ray
runs: the folder with one worker to Parquet, and a Parquet manifest of the same frames (plus a
corrupt one) with two workers to JSONL. The refusals run before Ray starts.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.pipeline import HarvestResult, PerceptionConfig
from pickpoint.scale import (
    FORMATS,
    ROW_COLUMNS,
    TIMING_COLUMNS,
    detect_ray,
    frame_specs,
    row_schema,
)

N_FRAMES = 6


def _config() -> PerceptionConfig:
    """Small input size for speed; the inference backend pinned to its default, so that both
    engines run the same one."""
    fields = {f.name: f.default for f in dataclasses.fields(PerceptionConfig)}
    pinned = {"backend": fields["backend"]} if "backend" in fields else {}
    return PerceptionConfig(imgsz=320, **pinned)


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    """Six 320x240 synthetic colour/depth PNG pairs with rig.yaml (the folder layout of
    ``pickpoint synth``'s raw/)."""
    from pickpoint.data.synth import SceneGenerator, SynthParams
    from pickpoint.rgbd import CameraRig

    folder = tmp_path_factory.mktemp("frames")
    gen = SceneGenerator(SynthParams(width=320, height=240), seed=7)
    for i in range(N_FRAMES):
        gen.frame(i).rgbd_frame().save(folder / f"f{i}_color.png", folder / f"f{i}_depth.png")
    CameraRig.from_intrinsics(gen.intrinsics).save(folder / "rig.yaml")
    return folder


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             logging_level=logging.WARNING)  # fmt: skip
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def local_results(frames, tmp_path_factory):
    """{frame id: HarvestResult} of the local engine (``pickpoint detect``'s run_detect)."""
    from pickpoint.pipeline.commands import run_detect

    out = tmp_path_factory.mktemp("local")
    results, failures = run_detect(frames, out, model="default", config=_config(),
                                   overlays=False, quiet=True)  # fmt: skip
    assert failures == []
    return {r.frame_id: r for r in results}


@pytest.fixture(scope="module")
def parquet_run(frames, local_ray, tmp_path_factory):
    out = tmp_path_factory.mktemp("ray1") / "out"
    summary = detect_ray(frames, out, weights="default", config=_config(), workers=1,
                         batch_size=4)  # fmt: skip
    return summary, pq.read_table(out / "frames.parquet")


@pytest.fixture(scope="module")
def jsonl_run(frames, local_ray, tmp_path_factory):
    """Manifest source (relative and file:// paths, one corrupt frame last), 2 workers, JSONL."""
    root = tmp_path_factory.mktemp("ray2")
    bad = root / "bad_color.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n not really a PNG")
    colors = [f"file://{frames / f'f{i}_color.png'}" for i in range(N_FRAMES)] + [bad.name]
    depths = [str(frames / f"f{i}_depth.png") for i in range(N_FRAMES)] + [None]
    manifest = root / "frames.parquet"
    pq.write_table(pa.table({"color": colors, "depth": depths}), manifest)
    out = root / "out"
    summary = detect_ray(manifest, out, config=_config(), rig=frames / "rig.yaml", workers=2,
                         batch_size=2, output_format="jsonl")  # fmt: skip
    lines = (out / "frames.jsonl").read_text().splitlines()
    return summary, [json.loads(line) for line in lines]


def _without_timings(doc: dict) -> dict:
    return {k: v for k, v in doc.items() if k != "timings_ms"}


def _close(a, b, tol=1e-6) -> bool:
    """Equal JSON documents, numbers within ``tol`` (null = NaN on both sides)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], tol) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y, tol) for x, y in zip(a, b, strict=True))
    if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
        return math.isclose(a, b, rel_tol=0.0, abs_tol=tol)
    return a == b


def test_ray_rows_equal_the_local_results(parquet_run, local_results):
    summary, table = parquet_run
    rows = table.to_pylist()
    assert [r["frame_id"] for r in rows] == [f"f{i}" for i in range(N_FRAMES)]  # input order
    assert summary["frames"] == summary["ok"] == N_FRAMES and summary["failed"] == 0
    assert sum(len(r) for r in local_results.values()) > 5  # the comparison has targets in it
    for row in rows:
        local = local_results[row["frame_id"]]
        ray_doc, local_doc = json.loads(row["result"]), local.to_dict()
        assert _close(_without_timings(ray_doc), _without_timings(local_doc)), row["frame_id"]
        res = HarvestResult.from_json(row["result"])
        np.testing.assert_allclose(res.xyxy, local.xyxy, atol=1e-6)
        np.testing.assert_allclose(res.points_xyz_camera, local.points_xyz_camera, atol=1e-6)
        assert res.class_id.tolist() == local.class_id.tolist()
        assert row["n_targets"] == len(local) and row["n_pickable"] == local.pickable.sum()
        assert row["ok"] and row["error"] is None and row["total_ms"] > 0
    assert summary["targets"] == sum(len(r) for r in local_results.values())


def test_two_workers_manifest_and_jsonl_give_the_same_rows(parquet_run, jsonl_run, frames):
    (_, table), (summary, rows) = parquet_run, jsonl_run
    one = table.to_pylist()
    assert len(rows) == N_FRAMES + 1 and [r["index"] for r in rows] == list(range(N_FRAMES + 1))
    stable = [c for c in ROW_COLUMNS if c not in TIMING_COLUMNS and c not in ("color", "result")]
    for a, b in zip(one, rows[:N_FRAMES], strict=True):
        assert {c: a[c] for c in stable} == {c: b[c] for c in stable}
        assert b["color"] == str(frames / f"{b['frame_id']}_color.png")  # file:// resolved
        assert _without_timings(json.loads(a["result"])) == _without_timings(
            json.loads(b["result"])
        )
    bad = rows[-1]  # the corrupt frame is recorded, the run went on
    assert bad["frame_id"] == "bad" and bad["ok"] is False and bad["result"] is None
    assert "bad_color.png" in bad["error"] and bad["decode_ms"] is None  # NaN -> null
    assert summary["failed"] == 1 and summary["ok"] == N_FRAMES
    assert summary["failures"][0][2] == bad["error"]


def test_files_round_trip(parquet_run, jsonl_run):
    (s1, table), (s2, rows) = parquet_run, jsonl_run
    assert table.schema.equals(row_schema())
    assert list(rows[0]) == list(ROW_COLUMNS)
    for s in (s1, s2):
        out = Path(s["results"]).parent
        assert json.loads((out / "summary.json").read_text()) == s
        assert sorted(p.name for p in out.iterdir()) == sorted(
            [FORMATS[s["format"]], "summary.json"]
        )  # no .partial left
    for row in rows[:N_FRAMES]:
        res = HarvestResult.from_json(row["result"])
        assert len(res) == row["n_targets"] and json.loads(row["counts"]) == res.counts


# ---- refusals: before Ray starts ------------------------------------------------------------
def test_sources_are_refused_with_their_message(frames, tmp_path):
    with pytest.raises(ConfigError, match=r"s3:// scheme is not supported.*file:// URIs"):
        frame_specs(["s3://bucket/f0_color.png"])
    with pytest.raises(FileFormatError, match=r"sources\[1\]: frame file .*nope.png not found"):
        frame_specs([frames / "f0_color.png", frames / "nope.png"])
    manifest = tmp_path / "m.parquet"
    pq.write_table(pa.table({"rgb": ["a.png"]}), manifest)
    with pytest.raises(FileFormatError, match=r"m.parquet: manifest has no 'color' column "
                       r"\(columns: rgb\)"):  # fmt: skip
        frame_specs(manifest)
    pq.write_table(
        pa.table({"color": [str(frames / "f0_color.png")], "depth": ["gone.png"]}), manifest
    )
    with pytest.raises(FileFormatError, match=r"m.parquet row 0: depth file .*gone.png not found"):
        frame_specs(manifest)
    # a listed colour file is paired with its depth by the folder's own rules
    specs, rig = frame_specs([f"file://{frames / 'f3_color.png'}"])
    assert [(s.frame_id, s.depth.name) for s in specs] == [("f3", "f3_depth.png")]
    assert rig == frames / "rig.yaml"


def test_an_existing_output_folder_is_refused(frames, tmp_path):
    (tmp_path / "keep.txt").write_text("x")
    with pytest.raises(FileFormatError, match=r"--out .* is not empty.*overwrite=True"):
        detect_ray(frames, tmp_path)
    with pytest.raises(ConfigError, match=r"--format must be one of parquet, jsonl, got 'csv'"):
        detect_ray(frames, tmp_path / "new", output_format="csv")
    with pytest.raises(ConfigError, match=r"workers must be an integer >= 1, got 0"):
        detect_ray(frames, tmp_path / "new", workers=0)


def test_the_detect_command_runs_the_ray_engine(frames, local_ray, local_results, tmp_path):
    """``pickpoint detect --engine ray`` (pipeline/commands.py hands over to pickpoint.scale)."""
    from pickpoint.cli import main

    out = tmp_path / "cli"
    code = main(["detect", str(frames), "--out", str(out), "--engine", "ray", "--imgsz", "320",
                 "--format", "jsonl", "--batch-size", "3"])  # fmt: skip
    assert code == 0
    rows = [json.loads(x) for x in (out / "frames.jsonl").read_text().splitlines()]
    assert [r["frame_id"] for r in rows] == [f"f{i}" for i in range(N_FRAMES)]
    for r in rows:
        doc = json.loads(r["result"])
        ref = local_results[r["frame_id"]].to_dict()
        assert _close(_without_timings(doc), _without_timings(ref))
