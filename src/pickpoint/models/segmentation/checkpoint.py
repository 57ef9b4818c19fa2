"""Segmentation checkpoints: a plain dict, read with ``torch.load(weights_only=True)`` only.

A pickpoint segmentation checkpoint (``weights/last.pt``, ``weights/best.pt``) holds tensors and
plain Python values only - no module, no class - so it always loads under PyTorch's restricted
unpickler, and there is no "trust" opt-in to give (docs/trust.md): a file that needs more than
that is not one of ours and is refused before anything in it runs. Keys:

==================  ===========================================================================
``format``          ``"pickpoint-segmentation"``; ``format_version`` 1
``variant``         registry name (:data:`~.deeplab.SEG_VARIANTS`), ``backbone``, ``encoder``
                    (smp name), ``output_stride``
``num_classes``     and ``names`` (list, index = class), ``ignore_index``
``imgsz``           letterbox size of inference; ``mean``/``std`` (RGB normalisation)
``state_dict``      the model's tensors
``epoch``           epochs completed; ``iteration`` (optimizer steps), ``best_fitness`` (best val
                    mIoU), ``metrics`` (of this epoch), ``train_args``
``optimizer``       SGD state (``last.pt`` only: what ``--resume`` needs)
==================  ===========================================================================
"""

from __future__ import annotations

import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

from pickpoint.errors import CheckpointError

__all__ = ["FORMAT", "FORMAT_VERSION", "REQUIRED_KEYS", "build_from_checkpoint",
           "read_checkpoint", "save_checkpoint", "strip_checkpoint"]  # fmt: skip

FORMAT = "pickpoint-segmentation"
FORMAT_VERSION = 1
REQUIRED_KEYS = ("format", "format_version", "variant", "backbone", "output_stride",
                 "num_classes", "names", "ignore_index", "imgsz", "mean", "std", "state_dict",
                 "epoch")  # fmt: skip


def plain(value: Any) -> Any:
    """``value`` with paths, tuples and numpy scalars turned into str/list/int/float, so that
    it pickles with plain types only (recursively through dicts and lists)."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k) if isinstance(k, Path) else k: plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def save_checkpoint(path: str | Path, ckpt: dict[str, Any]) -> Path:
    """Write ``ckpt`` with ``torch.save`` atomically (a temporary file, then rename)."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(ckpt, tmp)
    os.replace(tmp, path)
    return path


def strip_checkpoint(src: str | Path, dst: str | Path) -> Path:
    """Write ``src`` to ``dst`` for shipping: floating-point weights in float16 and no optimizer
    state (half the size of ``best.pt``; :func:`build_from_checkpoint` loads them back into the
    float32 model, whose predictions then differ only by float16 rounding)."""
    ckpt = read_checkpoint(src)
    ckpt.pop("optimizer", None)
    ckpt["state_dict"] = {k: v.half() if v.is_floating_point() else v
                          for k, v in ckpt["state_dict"].items()}  # fmt: skip
    return save_checkpoint(dst, ckpt)


def _refused(path: Path) -> CheckpointError:
    from pickpoint.models.checkpoints import unsafe_globals

    offending = unsafe_globals(path)
    shown = ", ".join(offending[:6]) + (f" and {len(offending) - 6} more" if len(offending) > 6
                                        else "")  # fmt: skip
    what = f"references {shown}" if offending else "needs more than tensors and plain values"
    return CheckpointError(
        f"{path}: refused: the checkpoint {what}; a pickpoint segmentation checkpoint holds "
        "only tensors and plain Python values, and loading this one could run code from the "
        "file (docs/trust.md)"
    )


def read_checkpoint(path: str | Path, num_classes: int | None = None) -> dict[str, Any]:
    """The checked dict of a segmentation checkpoint, read with ``weights_only=True``.

    Args:
        path: a ``.pt`` written by ``pickpoint train-seg``.
        num_classes: when given, the class count the caller expects.

    Raises:
        CheckpointError: missing/empty/not a torch file; refused by the restricted unpickler
            (names the offending globals); not a pickpoint segmentation checkpoint; missing
            keys; unknown variant; a class count other than ``num_classes``.
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: segmentation checkpoint not found")
    if path.stat().st_size == 0 or not zipfile.is_zipfile(path):
        raise CheckpointError(
            f"{path}: not a PyTorch checkpoint (expected the zip archive torch.save writes)"
        )
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, TypeError, AttributeError, ModuleNotFoundError) as exc:
        raise _refused(path) from exc
    except (RuntimeError, EOFError, ValueError, OSError) as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: not a loadable checkpoint ({detail})") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        found = sorted(map(str, ckpt))[:8] if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(
            f"{path}: not a pickpoint segmentation checkpoint (expected a dict with format "
            f"{FORMAT!r}, written by pickpoint train-seg; found {found})"
        )
    if ckpt.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: segmentation checkpoint format_version {ckpt.get('format_version')!r}; "
            f"this pickpoint reads version {FORMAT_VERSION}"
        )
    missing = [k for k in REQUIRED_KEYS if k not in ckpt]
    if missing:
        raise CheckpointError(f"{path}: segmentation checkpoint lacks {', '.join(missing)}")
    from pickpoint.models.segmentation.deeplab import SEG_VARIANTS

    if ckpt["variant"] not in SEG_VARIANTS:
        raise CheckpointError(
            f"{path}: unknown segmentation variant {ckpt['variant']!r} (this pickpoint knows "
            f"{', '.join(SEG_VARIANTS)})"
        )
    n = ckpt["num_classes"]
    if not isinstance(n, int) or not isinstance(ckpt["names"], list) or len(ckpt["names"]) != n:
        raise CheckpointError(f"{path}: num_classes {n!r} does not match names {ckpt['names']!r}")
    if num_classes is not None and n != num_classes:
        raise CheckpointError(
            f"{path}: the checkpoint has {n} classes ({', '.join(ckpt['names'])}) but "
            f"{num_classes} were expected"
        )
    return ckpt


def build_from_checkpoint(ckpt: dict[str, Any], path: str | Path = "checkpoint") -> Any:
    """The model of a checked checkpoint dict, weights loaded (strict)."""
    from pickpoint.errors import PickpointError
    from pickpoint.models.segmentation.deeplab import build_segmentation_model

    try:
        model = build_segmentation_model(ckpt["variant"], ckpt["num_classes"], ckpt["backbone"])
    except PickpointError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    try:
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except (RuntimeError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(
            f"{path}: weights do not fit a {ckpt['variant']} ({ckpt['backbone']}) model "
            f"with {ckpt['num_classes']} classes ({first})"
        ) from None
    return model
