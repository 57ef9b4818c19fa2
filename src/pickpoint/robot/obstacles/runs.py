"""What ``pickpoint obstacles evaluate | scene | watch`` run (seed 002 §2.2.1, docs/obstacles.md).

* :func:`run_obstacle_evaluation` - :func:`~.evaluate.evaluate_monitor` on generated aisles,
  written as ``table.md``, ``records.json`` and ``command.txt``;
* :func:`write_aisle_frames` - generated aisle frames in the folder layout every pickpoint
  frame source reads (``<stem>_color.png`` + ``<stem>_depth.png``, ``rig.yaml``), with
  ``<stem>_truth.json`` beside them; a drive-by sequence with ``sequence=True``;
* :func:`watch` - the monitor over any frame source (a folder, a ROS bag, a RealSense), one
  decision per frame, written as ``decisions.jsonl``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.robot.obstacles.config import ObstacleConfig, tof30_intrinsics
from pickpoint.robot.obstacles.evaluate import ObstacleReport, evaluate_monitor
from pickpoint.robot.obstacles.monitor import ObstacleDecision, ObstacleMonitor

__all__ = ["decision_record", "run_obstacle_evaluation", "watch", "write_aisle_frames"]


def _config(path: str | Path | None) -> ObstacleConfig:
    return ObstacleConfig.load(path) if path else ObstacleConfig()


def run_obstacle_evaluation(
    out_dir: str | Path | None,
    n_frames: int = 200,
    seed: int = 0,
    config_path: str | Path | None = None,
) -> ObstacleReport:
    """Evaluate the monitor on ``n_frames`` generated aisles and write the report to ``out_dir``.

    Raises:
        ConfigError: ``n_frames`` < 1, or a bad obstacles YAML (the field named).
    """
    from pickpoint.errors import ConfigError

    if n_frames < 1:
        raise ConfigError(f"obstacles evaluate needs --frames >= 1, got {n_frames}")
    report = evaluate_monitor(n_frames=n_frames, seed=seed, config=_config(config_path))
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        title = "# Obstacle zones on generated aisles (seed 002 §2.2.1)\n\n"
        (out / "table.md").write_text(title + report.to_markdown().rstrip() + "\n")
        (out / "records.json").write_text(report.to_json() + "\n")
        cfg = f" --config {config_path}" if config_path else ""
        (out / "command.txt").write_text(
            f"pickpoint obstacles evaluate --out {out_dir} --frames {n_frames} --seed {seed}{cfg}\n"
        )
    return report


def _truth_dict(truth: Any) -> dict[str, Any]:
    """JSON-safe truth of one frame (objects with their expected zone, the expected command)."""
    objects = []
    for o in truth.objects:
        d = asdict(o)
        objects.append({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()})
    return {"command": truth.command, "objects": objects}


def write_aisle_frames(
    out_dir: str | Path,
    n_frames: int = 10,
    seed: int = 0,
    sequence: bool = False,
    speed_m_s: float = 0.5,
    fps: float = 10.0,
) -> Path:
    """Write generated aisle frames with their truth (layout in the module docstring).

    Args:
        out_dir: folder (created).
        n_frames: frames to write (>= 1).
        seed: the one seed; same seed, same bytes.
        sequence: one aisle driven through at ``speed_m_s`` and ``fps`` (objects come closer each
            frame: the hysteresis case) instead of independent aisles.
    """
    import cv2
    import yaml

    from pickpoint.errors import ConfigError
    from pickpoint.files import mark_incomplete
    from pickpoint.rgbd.camera import CameraRig
    from pickpoint.robot.obstacles.aisle_scene import aisle_sequence, render_aisle

    if n_frames < 1:
        raise ConfigError(f"obstacles scene needs --frames >= 1, got {n_frames}")
    out = Path(out_dir)
    marker = mark_incomplete(out, f"pickpoint aisle frames, seed {seed}")
    rng = np.random.default_rng(seed)
    intr = tof30_intrinsics()
    frames: Iterator[tuple[np.ndarray, np.ndarray, Any]]
    if sequence:
        frames = aisle_sequence(rng, n_frames, speed_m_s=speed_m_s, fps=fps, intrinsics=intr)
    else:
        frames = (render_aisle(rng, intr) for _ in range(n_frames))
    for i, (color, depth, truth) in enumerate(frames):
        stem = f"aisle_{i:04d}"
        cv2.imwrite(str(out / f"{stem}_color.png"), cv2.cvtColor(color, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(out / f"{stem}_depth.png"), depth)
        (out / f"{stem}_truth.json").write_text(json.dumps(_truth_dict(truth), indent=1) + "\n")
    CameraRig.from_intrinsics(intr).save(out / "rig.yaml")
    (out / "obstacles.yaml").write_text(  # the mount the frames were rendered with
        yaml.safe_dump(ObstacleConfig().to_dict(), sort_keys=False)
    )
    marker.unlink()
    return out


def decision_record(frame_id: str, decision: ObstacleDecision) -> dict[str, Any]:
    """One JSON-safe line of ``decisions.jsonl``."""
    return {
        "frame": frame_id,
        "command": decision.command,
        "raw_command": decision.raw_command,
        "zone": decision.zone,
        "blind": decision.blind,
        "reason": decision.reason,
        "latency_ms": round(1e3 * decision.latency_s, 3),
        "obstacles": [
            {
                "zone": o.zone,
                "distance_m": round(float(o.distance_m), 4),
                "diameter_m": round(float(o.diameter_m), 4),
                "height_m": round(float(o.height_m), 4),
                "lateral_m": round(float(o.lateral_m), 4),
                "bbox_px": [int(v) for v in o.bbox],
            }
            for o in decision.obstacles
        ],
    }


def watch(
    source: str | Path,
    out_dir: str | Path | None = None,
    rig: str | Path | None = None,
    config_path: str | Path | None = None,
    max_frames: int | None = None,
) -> list[dict[str, Any]]:
    """Run one :class:`~.monitor.ObstacleMonitor` over the frames of ``source`` in order.

    The source is anything ``pickpoint detect`` reads (:func:`pickpoint.rgbd.sources.open_source`);
    its rig gives the forward sensor's intrinsics, the obstacles YAML its mount. A frame without
    depth is refused (the monitor needs depth; docs/obstacles.md); a frame whose depth the reader
    refuses as unusable (all zero) is a blind frame: "stop, sensor blind", and the loop goes on.

    Returns:
        One :func:`decision_record` per frame; also written to ``out_dir/decisions.jsonl``.
    """
    from pickpoint.errors import CalibrationError, ConfigError, DepthError, ShapeError
    from pickpoint.rgbd.sources import open_source

    if max_frames is not None and max_frames < 1:
        raise ConfigError(f"obstacles watch needs --max-frames >= 1, got {max_frames}")
    cfg = _config(config_path)
    src = open_source(source, rig=rig)
    monitor: ObstacleMonitor | None = None
    records: list[dict[str, Any]] = []
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    sink = open(out / "decisions.jsonl", "w") if out is not None else None

    def emit(rec: dict[str, Any]) -> None:
        records.append(rec)
        if sink is not None:  # one line per frame, flushed: a killed watch keeps what it saw
            sink.write(json.dumps(rec) + "\n")
            sink.flush()

    try:
        for k, item in enumerate(src):
            if max_frames is not None and k >= max_frames:
                break
            try:
                frame = item.load()
            except (ShapeError, CalibrationError) as exc:  # e.g. frame and rig sizes differ
                if str(exc).startswith(str(item.origin).split(" + ")[0]):  # names it already
                    raise
                raise type(exc)(
                    f"{item.origin}: {exc} (the rig is --rig, else the source's own)"
                ) from None
            except DepthError as exc:  # e.g. an all-zero depth image: blind, never "go"
                if src.rig is None:
                    raise
                monitor = monitor or ObstacleMonitor(cfg, src.rig.color)
                W, H = src.rig.color.size
                dec = monitor.update(np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint16))
                rec = decision_record(item.frame_id, dec)
                rec["reason"] += f" ({exc})"
                emit(rec)
                continue
            if getattr(frame, "depth", None) is None:
                raise DepthError(f"{item.origin}: no depth; the obstacle monitor needs depth")
            if frame.rig is None:
                raise CalibrationError(
                    f"{item.origin}: no camera rig; give --rig (the forward sensor's intrinsics)"
                )
            frame = frame.registered()
            if monitor is None:
                monitor = ObstacleMonitor(cfg, frame.rig.color)
            stamp = None if item.stamp_ns is None else item.stamp_ns * 1e-9
            emit(decision_record(item.frame_id, monitor.update(frame.color, frame.depth, stamp)))
    finally:
        if sink is not None:
            sink.close()
    return records
