"""Export an Ultralytics checkpoint to ONNX once, and cache the file beside the checkpoint.

The export is Ultralytics' public ``model.export(format="onnx", ...)`` with :data:`SETTINGS`:

- ``dynamic=True`` (batch, height and width axes): one file runs the pipeline's rect-letterboxed
  frames of any size and ctd's ROI patch batches (seed 002 §2.2.3) of any count. Measured on the
  shipped StarBL-YOLO at the pipeline's input (imgsz 256: a 640x480 frame becomes 1x4x192x256;
  2 shared, contended CPU cores, ORT 1.32, ORT_ENABLE_ALL, best of 15), a static export of
  exactly that shape took 1.06x and 0.87x the dynamic one's time in two runs (46.1 vs 43.7 ms,
  13.6 vs 15.8 ms; docs/benchmarks.md, "Inference backends", lever "static ... export"): no
  consistent gain above the machine's noise, so one dynamic file is kept rather than one static
  file per input shape (and a re-export per ctd patch size).
- ``simplify=True`` (onnxslim), ``nms=False`` (NMS runs in NumPy, :mod:`.onnx_ops`, with the
  pipeline's per-call ``conf``/``iou``/``max_det``, which an NMS baked into the graph would fix),
  fp32 (no ``half``/``quantize``: parity with the torch backend), a pinned ``opset``.

Cache: ``<checkpoint folder>/<stem>.<key12>.onnx``, ``key12`` the first 12 hex digits of
:func:`cache_key` (sha256 of the checkpoint's bytes, the settings and the Ultralytics/torch
versions), so a changed checkpoint, setting or exporter never reuses a stale file. If that
folder is not writable: ``$PICKPOINT_CACHE/onnx/``, else ``~/.cache/pickpoint/onnx/``. The file
is written to a temporary folder beside its destination and moved there with ``os.replace``, so
two processes exporting at once each leave a complete file and a reader never sees half of one.

The one reach into Ultralytics beyond ``export``: the exporter names its output after the
model's ``pt_path`` (set by Ultralytics' checkpoint loader); it is pointed at the temporary
folder for the call and restored after. ``tests/pipeline/test_backends.py`` fails if a release
stops honouring it.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError

__all__ = ["SETTINGS", "cache_dir", "cache_key", "cached_onnx", "export_onnx"]

#: Export settings (part of the cache key). ``imgsz`` is added per model (the traced shape).
SETTINGS: dict[str, Any] = {
    "format": "onnx",
    "dynamic": True,
    "simplify": True,
    "nms": False,
    "opset": 18,
    "batch": 1,
}

_DIGEST_MEMO: dict[tuple[str, int, int], str] = {}


def _file_digest(path: Path) -> str:
    """sha256 of a file's bytes, memoised on (path, size, mtime) within the process."""
    st = path.stat()
    memo = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if memo not in _DIGEST_MEMO:
        h = hashlib.sha256()
        with path.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        _DIGEST_MEMO[memo] = h.hexdigest()
    return _DIGEST_MEMO[memo]


def cache_key(checkpoint: str | Path, settings: dict[str, Any]) -> str:
    """sha256 hex of the checkpoint's bytes + the export ``settings`` + the Ultralytics and
    torch versions: the name under which its ONNX export is cached."""
    import torch
    import ultralytics

    h = hashlib.sha256()
    h.update(_file_digest(Path(checkpoint)).encode())
    h.update(json.dumps(settings, sort_keys=True, default=str).encode())
    h.update(f"ultralytics {ultralytics.__version__} torch {torch.__version__}".encode())
    return h.hexdigest()


def cache_dir() -> Path:
    """Fallback folder of exports whose checkpoint folder is read-only:
    ``$PICKPOINT_CACHE/onnx`` when that variable is set, else ``~/.cache/pickpoint/onnx``."""
    root = os.environ.get("PICKPOINT_CACHE")
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "pickpoint"
    return base / "onnx"


def _is_writable(folder: Path) -> bool:
    """Whether files can be created in ``folder`` (tried, not just ``os.access``)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".pp-probe-", dir=folder)
    except OSError:
        return False
    os.close(fd)
    os.unlink(probe)
    return True


def cached_onnx(checkpoint: str | Path, settings: dict[str, Any]) -> tuple[Path, list[Path]]:
    """Where the export of ``checkpoint`` with ``settings`` lives: (the path to write, every
    path to look in - beside the checkpoint first, then :func:`cache_dir`)."""
    ckpt = Path(checkpoint)
    name = f"{ckpt.stem}.{cache_key(ckpt, settings)[:12]}.onnx"
    beside, fallback = ckpt.parent / name, cache_dir() / name
    target = beside if _is_writable(ckpt.parent) else fallback
    return target, [beside, fallback]


@contextlib.contextmanager
def _quiet():
    """Ultralytics' exporter logs a dozen lines at INFO even with ``verbose=False``."""
    from ultralytics.utils import LOGGER

    level = LOGGER.level
    LOGGER.setLevel(logging.WARNING)
    try:
        yield
    finally:
        LOGGER.setLevel(level)


def export_onnx(model: Any, imgsz: int = 640) -> Path:
    """The cached ONNX export of an Ultralytics ``model`` loaded from a checkpoint; exported
    (once) when no file with the checkpoint's key exists.

    Args:
        model: an Ultralytics ``YOLO`` (``PickpointYOLO``) with ``ckpt_path`` set.
        imgsz: square size the graph is traced at; all axes stay dynamic.

    Returns:
        path of the ``.onnx`` file.
    """
    ckpt = getattr(model, "ckpt_path", None)
    if not ckpt or not Path(str(ckpt)).is_file():
        raise ConfigError(f"ONNX export needs a model loaded from a checkpoint file, got {ckpt!r}")
    settings = {**SETTINGS, "imgsz": int(imgsz)}
    target, candidates = cached_onnx(ckpt, settings)
    for path in candidates:
        if path.is_file():
            return path
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.stem}-", dir=target.parent))
    net = model.model
    had = hasattr(net, "pt_path")
    old = getattr(net, "pt_path", None)
    try:
        net.pt_path = str(tmp / f"{Path(str(ckpt)).stem}.pt")
        args = {k: v for k, v in settings.items() if k != "format"}
        with _quiet():
            out = Path(str(model.export(format="onnx", verbose=False, **args)))
        if out.parent.resolve() != tmp.resolve():
            raise ConfigError(
                f"Ultralytics wrote the ONNX export to {out}, not into {tmp}: the exporter no "
                "longer names its output after the model's pt_path"
            )
        os.replace(out, target)
    finally:
        if had:
            net.pt_path = old
        else:
            del net.pt_path
        shutil.rmtree(tmp, ignore_errors=True)
    return target
