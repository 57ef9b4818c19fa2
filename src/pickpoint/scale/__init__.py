"""Archive-scale batch inference: ``HarvestPerception`` over many frames with Ray Data.

:func:`detect_ray` reads frame references (paths) from a folder, a list or a Parquet manifest,
runs an actor pool with one model per actor and writes one row per frame (Parquet or JSONL);
:mod:`pickpoint.scale.commands` adds ``--engine ray`` and its options to ``pickpoint detect``.
Depends on the pipeline's public API and rgbd only; nothing but the CLI imports it
(docs/scale.md). Ray (``pip install pickpoint[scale]``) is imported on first use.

Example:
    >>> from pickpoint.scale import detect_ray
    >>> summary = detect_ray("frames/", "runs/ray", workers=2)  # doctest: +SKIP
    >>> summary["frames"], summary["failed"]  # doctest: +SKIP
    (24, 0)
"""

from pickpoint.scale.commands import add_engine_arguments, run_from_args
from pickpoint.scale.frames import MANIFEST_COLUMNS, SUPPORTED_SCHEMES, frame_specs, local_path
from pickpoint.scale.output import FORMATS
from pickpoint.scale.run import RayRunError, detect_ray
from pickpoint.scale.worker import ROW_COLUMNS, TIMING_COLUMNS, FrameWorker, row_schema

__all__ = [
    "FORMATS",
    "MANIFEST_COLUMNS",
    "ROW_COLUMNS",
    "SUPPORTED_SCHEMES",
    "TIMING_COLUMNS",
    "FrameWorker",
    "RayRunError",
    "add_engine_arguments",
    "detect_ray",
    "frame_specs",
    "local_path",
    "row_schema",
    "run_from_args",
]
