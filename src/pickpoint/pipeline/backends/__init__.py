"""Selectable inference backends of the pipeline: Ultralytics/PyTorch or ONNX Runtime.

Every method reaches the network only through ``model.predict(...)`` and reads
``r.boxes``/``r.keypoints`` (docs/backends.md), so a backend is an object
with that ``predict`` and the Ultralytics model's metadata. Two exist:

- ``"torch"``: the Ultralytics model itself (``PickpointYOLO``), unchanged;
- ``"onnx"``: :class:`OnnxYOLO`, the same checkpoint exported once to ONNX
  (:mod:`.onnx_export`, cached beside the checkpoint) and run by ONNX Runtime with NumPy/OpenCV
  pre- and post-processing that replicate Ultralytics' (:mod:`.onnx_ops`).

``"auto"`` (the :class:`~pickpoint.pipeline.PerceptionConfig` default) takes ``onnx`` when
``onnxruntime`` imports, else ``torch``; it is faster per frame on CPU (docs/benchmarks.md,
"Inference backends").

Example:
    >>> resolve_backend("torch")
    'torch'
"""

from __future__ import annotations

import argparse
import importlib.util
import warnings
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError, PickpointError

__all__ = [
    "BACKENDS",
    "BackendFallbackWarning",
    "OnnxYOLO",
    "add_backend_argument",
    "backend_of",
    "resolve_backend",
    "wrap_model",
]

#: The backends a model can run on; ``"auto"`` is also accepted wherever a name is.
BACKENDS: tuple[str, ...] = ("torch", "onnx")


class BackendFallbackWarning(UserWarning):
    """``backend="auto"`` wanted ONNX Runtime but the model could not be exported or loaded
    there; it runs on PyTorch instead (the reason is in the message)."""


def _onnxruntime_available() -> bool:
    return importlib.util.find_spec("onnxruntime") is not None


def resolve_backend(name: str) -> str:
    """``"torch"``, ``"onnx"`` or ``"auto"`` -> the backend to use.

    ``"auto"`` is ``"onnx"`` when ``onnxruntime`` is installed, else ``"torch"``. An unknown
    name, or ``"onnx"`` without ``onnxruntime``, raises :class:`ConfigError` naming the choices.
    """
    if not isinstance(name, str) or name not in (*BACKENDS, "auto"):
        raise ConfigError(
            f"unknown inference backend {name!r}; choose one of {', '.join((*BACKENDS, 'auto'))}"
        )
    if name == "auto":
        return "onnx" if _onnxruntime_available() else "torch"
    if name == "onnx" and not _onnxruntime_available():
        raise ConfigError(
            "inference backend 'onnx' needs the onnxruntime package (pip install onnxruntime), "
            "or choose backend 'torch'"
        )
    return name


def _not_exportable(model: Any) -> str | None:
    """Why ``model`` cannot run on ONNX Runtime, or ``None`` when it can be exported."""
    if not callable(getattr(model, "export", None)):
        return f"{type(model).__name__} is not an Ultralytics model (it has no .export)"
    ckpt = getattr(model, "ckpt_path", None)
    if not ckpt:
        return (
            f"{type(model).__name__} was not loaded from a checkpoint (no .ckpt_path), so there "
            "is no file to key the ONNX cache on; save it and load the .pt"
        )
    if not Path(str(ckpt)).is_file():
        return f"its checkpoint {ckpt} is not a file"
    return None


def wrap_model(
    model: Any,
    backend: str = "auto",
    device: str = "cpu",
    imgsz: int | None = None,
    threads: int | None = None,
) -> Any:
    """The model to call ``predict`` on for ``backend``.

    Args:
        model: an Ultralytics model (:class:`pickpoint.models.PickpointYOLO`) or any object with
            the same ``predict`` (a test double).
        backend: ``"torch"``, ``"onnx"`` or ``"auto"`` (see :func:`resolve_backend`).
        device: the config's device (``"cpu"``, ``"0"``...); ONNX Runtime uses CUDA only when it
            is asked for here and the CUDA provider is installed.
        imgsz: the size the ONNX graph is traced at (any size runs: the axes are dynamic).
        threads: ONNX Runtime intra-op threads; ``None``: the cores this process may use.

    Returns:
        ``model`` unchanged for ``torch``; an :class:`OnnxYOLO` around it for ``onnx``. Under
        ``auto`` an object that is not an Ultralytics checkpoint model stays on torch silently,
        and a model whose export fails stays on torch with a :class:`BackendFallbackWarning`;
        an explicit ``"onnx"`` raises :class:`ConfigError` with the reason in both cases.
    """
    chosen = resolve_backend(backend)
    if chosen == "torch":
        return model
    why = _not_exportable(model)
    if why is not None:
        if backend == "auto":
            return model
        raise ConfigError(f"backend 'onnx' cannot run this model: {why}")
    from pickpoint.pipeline.backends.onnx_runtime import OnnxYOLO

    try:
        return OnnxYOLO(model, device=device, imgsz=imgsz, threads=threads)
    except (PickpointError, RuntimeError, OSError, ValueError, ImportError) as exc:
        if backend != "auto":
            raise ConfigError(f"backend 'onnx' cannot run this model: {exc}") from exc
        warnings.warn(
            f"backend 'auto': ONNX Runtime could not run {model.ckpt_path} ({exc}); using PyTorch",
            BackendFallbackWarning,
            stacklevel=2,
        )
        return model


def backend_of(model: Any) -> str:
    """The backend a (wrapped) model runs on: ``"onnx"`` for an :class:`OnnxYOLO`, else
    ``"torch"``."""
    from pickpoint.pipeline.backends.onnx_runtime import OnnxYOLO

    return "onnx" if isinstance(model, OnnxYOLO) else "torch"


def add_backend_argument(parser: argparse.ArgumentParser) -> argparse.Action:
    """Add ``--backend {auto,torch,onnx}`` to a command (``pickpoint detect``); its value goes
    to ``PerceptionConfig.backend`` / ``HarvestPerception(backend=)``; ``None`` when not given
    (the config file's, else ``auto``)."""
    return parser.add_argument(
        "--backend",
        choices=("auto", *BACKENDS),
        default=None,
        help="inference backend: onnx (ONNX Runtime, exported once and cached beside the "
        "checkpoint), torch (Ultralytics/PyTorch) or auto (onnx when onnxruntime is "
        "installed; the default). See docs/backends.md.",
    )


def __getattr__(name: str) -> Any:  # lazy: importing the package must not import onnxruntime
    if name == "OnnxYOLO":
        from pickpoint.pipeline.backends.onnx_runtime import OnnxYOLO

        return OnnxYOLO
    raise AttributeError(name)
