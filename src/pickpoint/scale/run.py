"""``detect_ray``: harvest perception over an archive of frames with a Ray Data actor pool.

The same per-frame work as ``pickpoint detect`` (:class:`pickpoint.pipeline.HarvestPerception`
on frames paired by :func:`pickpoint.rgbd.sources.discover`), spread over ``workers`` actors
that each hold one model; results are one row per frame in a Parquet or JSONL file
(docs/scale.md). A local Ray is started in-process unless one is running or ``ray_address``
names a cluster.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError, PickpointError
from pickpoint.scale.frames import frame_specs, frame_table
from pickpoint.scale.output import SUMMARY_FILE, RowWriter, prepare_out, results_file
from pickpoint.scale.worker import FrameFailure, FrameWorker

__all__ = ["RayRunError", "SUMMARY_SCHEMA", "detect_ray"]

SUMMARY_SCHEMA = "pickpoint.scale_summary/1"
#: most batches in one block handed to an actor (bounds a task's length on large archives)
_MAX_BATCHES_PER_BLOCK = 64


class RayRunError(PickpointError, RuntimeError):
    """The Ray run stopped: a worker hit an internal error, the model could not be built on a
    worker, or the cluster failed. The message names the frame or the cause."""


def _config(config: Any, method: str | None) -> Any:
    from pickpoint.pipeline import PerceptionConfig

    if config is None:
        cfg = PerceptionConfig()
    elif isinstance(config, PerceptionConfig):
        cfg = config
    elif isinstance(config, str | Path):
        cfg = PerceptionConfig.load(config)
    elif isinstance(config, dict):
        cfg = PerceptionConfig.from_dict(config)
    else:
        raise ConfigError(f"config: expected a PerceptionConfig, a YAML path or a dict, got "
                          f"{type(config).__name__}")  # fmt: skip
    if method is not None:  # as `pickpoint detect --method` does
        cfg = PerceptionConfig.from_dict({**cfg.to_dict(), "method": method})
    return cfg


def _hand_eye(hand_eye: Any) -> list[list[float]] | None:
    from pickpoint.rgbd.transforms import check_rigid_transform, load_hand_eye

    if hand_eye is None:
        return None
    T = load_hand_eye(hand_eye) if isinstance(hand_eye, str | Path) else hand_eye
    return check_rigid_transform(T, "T_base_camera").tolist()


def _positive(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
    return value


def _blocks(table: Any, batch_size: int, workers: int) -> list[Any]:
    """Slices of the frame table: about four blocks per worker, each a whole number of
    batches, so that every actor gets work and a slow block does not hold back the rest."""
    per = math.ceil(table.num_rows / (batch_size * workers * 4))
    rows = batch_size * min(max(per, 1), _MAX_BATCHES_PER_BLOCK)
    return [table.slice(i, rows) for i in range(0, table.num_rows, rows)]


def _connect(ray_address: str | None, workers: int, cpus: float) -> tuple[Any, bool]:
    """``(ray, started)``: connect to ``ray_address``, reuse a running Ray, or start a local
    one sized for ``workers`` actors of ``cpus`` CPUs (at least this machine's CPUs)."""
    import ray

    if ray.is_initialized():
        return ray, False
    quiet = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
    try:
        if ray_address is not None:
            ray.init(address=ray_address, log_to_driver=False, logging_level=logging.WARNING)
        else:
            need = math.ceil(workers * cpus)
            ray.init(num_cpus=max(need, os.cpu_count() or 1), **quiet)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = f"the Ray cluster at {ray_address!r}" if ray_address else "a local Ray"
        raise RayRunError(f"could not start or reach {where}: {' '.join(str(exc).split())}"
                          ) from None  # fmt: skip
    return ray, True


def _stop_message(exc: BaseException) -> str:
    """The worker's own message when the chain carries a :class:`FrameFailure`."""
    seen = 0
    cur: BaseException | None = exc
    while cur is not None and seen < 10:
        text = str(cur)
        if FrameFailure.MARK in text:
            return text.split(FrameFailure.MARK, 1)[1].splitlines()[0].strip()
        cur, seen = cur.__cause__ or cur.__context__, seen + 1
    first = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "")
    return f"{type(exc).__name__}: {first}"


def detect_ray(
    sources: Any,
    out: str | Path,
    *,
    weights: str = "default",
    method: str | None = None,
    config: Any = None,
    rig: Any = None,
    hand_eye: Any = None,
    workers: int = 1,
    batch_size: int = 4,
    ray_address: str | None = None,
    output_format: str = "parquet",
    trust_checkpoint: bool = False,
    overwrite: bool = False,
    max_frames: int | None = None,
    cpus_per_worker: float = 1.0,
    gpus_per_worker: float = 0.0,
) -> dict[str, Any]:
    """Run harvest perception over ``sources`` with ``workers`` Ray actors; one row per frame.

    Args:
        sources: a folder or image (paired as ``pickpoint detect`` pairs them), a ``.parquet``
            manifest (columns ``color``, optional ``depth`` and ``frame_id``), or a list of
            folders, colour files and ``(colour, depth)`` pairs; local paths or ``file://``
            URIs (:mod:`pickpoint.scale.frames`).
        out: output folder, new or empty (or ``overwrite=True``): ``frames.parquet`` or
            ``frames.jsonl`` (columns: :func:`pickpoint.scale.worker.row_schema`) and
            ``summary.json`` (the returned dict).
        weights, method, config, trust_checkpoint: as ``HarvestPerception``'s ``model``,
            ``config.method``, ``config`` (a ``PerceptionConfig``, a YAML path or a dict) and
            ``trust_checkpoint``; each actor builds its own model from them.
        rig: a ``CameraRig`` or rig file for frames without one; default: the ``rig.yaml``
            beside the frames (or beside the manifest). hand_eye: ``T_base_camera`` as a
            file or a (4, 4) array in metres (checked as a rigid motion); default identity.
        workers: actors in the pool (one model each). batch_size: frames per call of an actor.
        ray_address: a cluster (``"ray://head:10001"``, ``"auto"``); default: a running Ray,
            else a local one started here and shut down afterwards.
        output_format: ``"parquet"`` or ``"jsonl"``. max_frames: only the first n frames.
        cpus_per_worker, gpus_per_worker: Ray resources of one actor; with
            ``gpus_per_worker > 0`` a config on ``device="cpu"`` runs on the actor's GPU
            (device ``"0"``, the one Ray assigned it).

    Rows come out in input order (folders: sorted frame ids). A frame whose input is bad
    (a ``PickpointError`` or an unreadable file) gets ``ok=False`` and its message in
    ``error``; the run goes on.

    Returns:
        the summary: ``frames``, ``ok``, ``failed``, ``targets``, ``pickable``, ``counts``
        (summed), ``failures`` (``[frame_id, colour path, message]``), ``results`` (file path),
        ``seconds`` (Ray startup excluded), ``startup_s``, ``frames_per_s``, ``workers``,
        ``batch_size``, ``format``, ``ray_address``, ``rig``.

    Raises:
        PickpointError: a source, rig, hand-eye, config, argument or ``out`` that cannot be
            used (before Ray starts); :class:`RayRunError` when the run stops (an internal
            error in a frame, a model a worker cannot build, a Ray failure), naming the frame.

    Example:
        >>> summary = detect_ray("frames/", "runs/ray", workers=2)  # doctest: +SKIP
        >>> import pyarrow.parquet as pq  # doctest: +SKIP
        >>> pq.read_table("runs/ray/frames.parquet").column("n_targets")  # doctest: +SKIP
    """
    from pickpoint.rgbd import CameraRig

    workers, batch_size = _positive("workers", workers), _positive("batch_size", batch_size)
    if max_frames is not None:
        _positive("max_frames", max_frames)
    if not (cpus_per_worker > 0 and gpus_per_worker >= 0):
        raise ConfigError(f"cpus_per_worker must be > 0 and gpus_per_worker >= 0, got "
                          f"{cpus_per_worker!r}, {gpus_per_worker!r}")  # fmt: skip
    out = Path(out)
    path = results_file(out, output_format)
    cfg = _config(config, method)
    if gpus_per_worker > 0 and cfg.device == "cpu":
        cfg = type(cfg).from_dict({**cfg.to_dict(), "device": "0"})
    specs, rig_path = frame_specs(sources)
    specs = specs[:max_frames] if max_frames else specs
    rig_obj = rig if isinstance(rig, CameraRig) or rig is None else CameraRig.load(rig)
    if rig_obj is None and rig_path is not None:
        rig_obj = CameraRig.load(rig_path)
    T = _hand_eye(hand_eye)
    prepare_out(out, overwrite)
    t_start = time.perf_counter()
    ray, started = _connect(ray_address, workers, cpus_per_worker)
    import ray.data as rd

    ctx = rd.DataContext.get_current()
    saved = (ctx.execution_options.preserve_order, ctx.enable_progress_bars,
             ctx.print_on_execution_start)  # fmt: skip
    data_log = logging.getLogger("ray.data")
    saved_level = data_log.level
    stats: dict[str, Any] = {"ok": 0, "targets": 0, "pickable": 0, "counts": {}, "failures": []}
    try:
        ctx.execution_options.preserve_order = True  # rows in input order
        ctx.enable_progress_bars = ctx.print_on_execution_start = False
        data_log.setLevel(logging.ERROR)  # no "progress bars disabled" notice per run
        t0 = time.perf_counter()
        ds = rd.from_arrow(_blocks(frame_table(specs), batch_size, workers)).map_batches(
            FrameWorker,
            batch_size=batch_size,
            batch_format="pyarrow",
            compute=rd.ActorPoolStrategy(size=workers),
            num_cpus=cpus_per_worker,
            num_gpus=gpus_per_worker or None,
            fn_constructor_kwargs=dict(
                weights=str(weights),
                config=cfg.to_dict(),
                rig=rig_obj,
                T_base_camera=T,
                method=None,
                trust_checkpoint=trust_checkpoint,
            ),  # fmt: skip
            udf_modifying_row_count=False,
        )
        with RowWriter(path, output_format) as writer:
            try:
                for table in ds.iter_batches(batch_format="pyarrow", batch_size=None):
                    writer.write(table)
                    _tally(stats, table)
            except PickpointError:
                raise
            except Exception as exc:
                raise RayRunError(
                    f"the Ray run stopped: {_stop_message(exc)} ({writer.rows} of {len(specs)} "
                    f"rows were written to {writer.partial})"
                ) from None
            if writer.rows != len(specs):
                raise RayRunError(f"the Ray run returned {writer.rows} rows for {len(specs)} "
                                  f"frames ({writer.partial})")  # fmt: skip
            writer.commit()
        seconds = time.perf_counter() - t0
    finally:
        ctx.execution_options.preserve_order, ctx.enable_progress_bars, \
            ctx.print_on_execution_start = saved  # fmt: skip
        data_log.setLevel(saved_level)
        if started:
            ray.shutdown()
    summary = {
        "schema": SUMMARY_SCHEMA, "engine": "ray", "frames": len(specs), "ok": stats["ok"],
        "failed": len(stats["failures"]), "targets": stats["targets"],
        "pickable": stats["pickable"], "counts": dict(sorted(stats["counts"].items())),
        "failures": stats["failures"], "results": str(path), "format": output_format,
        "workers": workers, "batch_size": batch_size, "ray_address": ray_address,
        "rig": _rig_name(rig, rig_path, rig_obj),
        "seconds": seconds, "startup_s": t0 - t_start, "frames_per_s": len(specs) / seconds,
    }  # fmt: skip
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary


def _rig_name(rig: Any, rig_path: Path | None, rig_obj: Any) -> str | None:
    """The rig file used, ``"given"`` for a ``CameraRig`` object, None without a rig."""
    if rig_obj is None:
        return None
    if rig is None:
        return str(rig_path)
    return str(rig) if isinstance(rig, str | Path) else "given"


def _tally(stats: dict[str, Any], table: Any) -> None:
    for row in table.select(["frame_id", "color", "ok", "error", "n_targets", "n_pickable",
                             "counts"]).to_pylist():  # fmt: skip
        if not row["ok"]:
            stats["failures"].append([row["frame_id"], row["color"], row["error"]])
            continue
        stats["ok"] += 1
        stats["targets"] += row["n_targets"]
        stats["pickable"] += row["n_pickable"]
        for k, v in json.loads(row["counts"]).items():
            stats["counts"][k] = stats["counts"].get(k, 0) + int(v)
