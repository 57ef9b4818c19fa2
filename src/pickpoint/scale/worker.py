"""The Ray Data actor of :func:`pickpoint.scale.detect_ray`: one ``HarvestPerception`` per actor.

:class:`FrameWorker` is handed to ``Dataset.map_batches`` as a class, so Ray builds it once per
actor of the pool (the model is loaded once, in ``__init__``) and calls it on batches of frame
references (:func:`pickpoint.scale.frames.frame_table`). Each batch is decoded inside the actor
with the folder source's loader (:func:`pickpoint.rgbd.sources.files.load_spec`), so pixels
never enter the object store; the actor returns one row per frame (:func:`row_schema`).
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

from pickpoint.errors import PickpointError

__all__ = ["FrameFailure", "FrameWorker", "ROW_COLUMNS", "TIMING_COLUMNS", "row_schema"]

#: flat timing columns, milliseconds: ``decode_ms`` (reading the files in the actor) and the
#: ``HarvestResult.timings_ms`` stages (``3d`` is ``spatial_ms``); NaN for a failed frame
TIMING_COLUMNS = ("decode_ms", "encode_ms", "model_ms", "post_ms", "spatial_ms", "total_ms")
_STAGES = {"encode_ms": "encode", "model_ms": "model", "post_ms": "post", "spatial_ms": "3d"}
#: every column of a result row, in file order (docs/scale.md, "Outputs")
ROW_COLUMNS = ("index", "frame_id", "color", "depth", "ok", "error", "n_targets", "n_pickable",
               "n_dropped", "counts", *TIMING_COLUMNS, "result")  # fmt: skip


class FrameFailure(RuntimeError):
    """A frame failed for a reason that is not bad input (a bug, a device error): the run stops.

    The message names the frame and its colour file; ``pickpoint.scale`` re-raises it on the
    driver as :class:`~pickpoint.errors.PickpointError` with that message."""

    MARK = "pickpoint.scale worker: "

    def __init__(self, message: str) -> None:
        super().__init__(self.MARK + message)


def row_schema() -> Any:
    """The ``pyarrow.Schema`` of a result row (:data:`ROW_COLUMNS`).

    ``index`` int64 (position in the input), ``frame_id``/``color`` string, ``depth`` string or
    null, ``ok`` bool, ``error`` the frame's PickpointError message or null, ``n_targets`` /
    ``n_pickable`` / ``n_dropped`` int64 (targets, pickable targets, removed by the working
    distance filter), ``counts`` the frame's ``counts`` as a JSON object string, the
    :data:`TIMING_COLUMNS` float64 ms, ``result`` the HarvestResult v2 JSON string (null when
    the frame failed).
    """
    import pyarrow as pa

    types = {"index": pa.int64(), "ok": pa.bool_(), "n_targets": pa.int64(),
             "n_pickable": pa.int64(), "n_dropped": pa.int64()}  # fmt: skip
    types.update({c: pa.float64() for c in TIMING_COLUMNS})
    return pa.schema([(c, types.get(c, pa.string())) for c in ROW_COLUMNS])


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


class FrameWorker:
    """Callable class for ``map_batches(FrameWorker, fn_constructor_kwargs=..., compute=...)``.

    Args (constructor keywords, all picklable):
        weights: ``HarvestPerception``'s ``model`` (``"default"``, a packaged name, a .pt path
            that every worker can open).
        config: ``PerceptionConfig.to_dict()`` output, or None for the defaults.
        rig: a :class:`~pickpoint.rgbd.CameraRig` for frames that carry none, or None.
        T_base_camera: (4, 4) nested list, metres, or None (identity).
        method: the post-processing method name, or None (the config's, else the model's).
        trust_checkpoint: load a .pt path with full trust (docs/trust.md).

    A model that cannot be built is not raised from ``__init__`` (Ray would restart the actor
    and hide the message); the first batch raises :class:`FrameFailure` naming it instead.
    """

    def __init__(
        self,
        weights: str = "default",
        config: dict[str, Any] | None = None,
        rig: Any = None,
        T_base_camera: list[list[float]] | None = None,
        method: str | None = None,
        trust_checkpoint: bool = False,
    ) -> None:
        import warnings

        import numpy as np

        from pickpoint.pipeline import HarvestPerception, NoRigWarning, PerceptionConfig

        warnings.simplefilter("ignore", NoRigWarning)  # the driver says it once
        self.rig = rig
        self.init_error: str | None = None
        try:
            cfg = PerceptionConfig.from_dict(config) if config is not None else None
            T = None if T_base_camera is None else np.asarray(T_base_camera, dtype=np.float64)
            self.perceive = HarvestPerception(weights, rig, T, cfg, trust_checkpoint, method)
        except Exception as exc:  # reported with the first batch, see the class docstring
            self.init_error = f"{type(exc).__name__}: {_one_line(exc)}"

    def __call__(self, batch: Any) -> Any:
        """``batch``: a ``pyarrow.Table`` of frame references; returns a table of
        :func:`row_schema`, one row per frame in the same order."""
        import pyarrow as pa

        if self.init_error is not None:
            raise FrameFailure(f"the model could not be built on this worker: {self.init_error}")
        refs = batch.to_pylist()
        rows = [self._row(ref) for ref in refs]
        return pa.Table.from_pylist(rows, schema=row_schema())

    def _row(self, ref: dict[str, Any]) -> dict[str, Any]:
        from pathlib import Path

        from pickpoint.rgbd.sources import FrameSpec
        from pickpoint.rgbd.sources.files import load_spec

        row: dict[str, Any] = {**ref, "ok": False, "error": None, "n_targets": 0, "n_pickable": 0,
                               "n_dropped": 0, "counts": "{}", "result": None}  # fmt: skip
        row.update({c: math.nan for c in TIMING_COLUMNS})
        fid, depth = ref["frame_id"], ref["depth"]
        spec = FrameSpec(fid, Path(ref["color"]), None if depth is None else Path(depth))
        try:
            t0 = time.perf_counter()
            frame = load_spec(spec, self.rig)
            t1 = time.perf_counter()
            res = self.perceive(frame, frame_id=fid)
            t2 = time.perf_counter()
            text = res.to_json(indent=None)
        except (PickpointError, OSError) as exc:  # bad input: recorded, the run goes on
            msg = _one_line(exc)
            row["error"] = msg if isinstance(exc, PickpointError) else f"cannot read ({msg})"
            return row
        except Exception as exc:
            raise FrameFailure(
                f"frame {fid} ({ref['color']}): internal error: {type(exc).__name__}: "
                f"{_one_line(exc)}"
            ) from exc
        row.update(ok=True, result=text, n_targets=len(res), n_pickable=int(res.pickable.sum()),
                   n_dropped=int(res.dropped_out_of_range),
                   counts=json.dumps(dict(sorted(res.counts.items()))),
                   decode_ms=(t1 - t0) * 1e3, total_ms=(t2 - t0) * 1e3)  # fmt: skip
        for col, stage in _STAGES.items():
            row[col] = float(res.timings_ms.get(stage, math.nan))
        return row
