"""The output folder of ``pickpoint synth``: preparing it, marking it incomplete, PNG writes.

:func:`_prepare_out` refuses a non-empty folder or, with ``--overwrite``, removes what an
earlier run wrote there (:data:`_OUTPUTS`); :func:`_mark_incomplete` puts
:data:`pickpoint.files.INCOMPLETE_MARKER` in it before the first file; :func:`_imwrite` writes
one PNG. Used by :func:`pickpoint.data.writer.write_dataset`, which re-exports these names.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.files import INCOMPLETE_MARKER, mark_incomplete


def _imwrite(path: Path, img: np.ndarray, level: int = 1) -> None:
    if not cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, level]):
        raise FileFormatError(f"{path}: OpenCV could not write the image")


_OUTPUTS = ("images", "labels", "raw", "annotations", "labelme", "data.yaml", "synth.yaml",
            "contact_sheet.png")  # fmt: skip


def encode_training_image(enc, color: np.ndarray, depth_mm: np.ndarray, rig, name: str):
    """The network image of one synthetic frame in encoding ``enc`` (the dataset writers').

    ``color`` (H, W, 3) uint8 RGB, ``depth_mm`` (H, W) uint16. A frame with no depth reading at
    all (possible with custom parameters) gets the encoding's colour-only form, its depth-derived
    channels 0 (an ``RGBDFrame`` refuses all-zero depth); an encoding without one is refused.
    """
    from pickpoint.rgbd import RGBDFrame
    from pickpoint.rgbd.encode import FAR_MM, NEAR_MM

    if depth_mm.any():
        return enc.encode(RGBDFrame(color, depth_mm, rig, frame_id=name), NEAR_MM, FAR_MM)
    if enc.encode_color_only is not None:
        return enc.encode_color_only(color)
    raise ConfigError(
        f"synth: frame {name} has no depth reading and encoding {enc.name!r} "
        "cannot encode a frame without depth"
    )


def _prepare_out(out: Path, overwrite: bool) -> None:
    """Refuse a non-empty output folder (stale frames of an earlier run would mix in), or, with
    ``overwrite``, remove only what a previous ``pickpoint synth`` wrote there."""
    import shutil

    if out.exists() and not out.is_dir():
        raise ConfigError(f"synth: --out {out} exists and is not a folder")
    if not out.exists() or not any(out.iterdir()):
        return
    if not overwrite:
        if (out / INCOMPLETE_MARKER).exists():
            raise ConfigError(
                f"synth: --out {out} holds an interrupted run ({INCOMPLETE_MARKER} is there); "
                "pass --overwrite to write it again, or choose a new folder"
            )
        raise ConfigError(
            f"synth: --out {out} is not empty; choose a new folder or pass --overwrite"
        )
    _mark_incomplete(out)  # first: a removal cut short must not leave a "complete" folder
    for name in _OUTPUTS:
        p = out / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def _mark_incomplete(out: Path) -> None:
    """Create ``out`` with :data:`INCOMPLETE_MARKER` in it, before any other file is written;
    :func:`write_dataset` removes the marker after its last file (``synth.yaml``)."""
    try:
        mark_incomplete(
            out,
            "pickpoint synth is writing this folder (or was interrupted): do not train on it; "
            "run `pickpoint synth --overwrite` to write it again",
        )
    except OSError as exc:
        raise FileFormatError(f"synth: cannot write to --out {out} ({exc})") from None


def _settle(jobs: list, limit: int = 16) -> list:
    """Wait for the background PNG writes once more than ``limit`` are queued (bounds memory and
    surfaces a write error early); returns the list still pending."""
    if len(jobs) <= limit:
        return jobs
    for j in jobs:
        j.result()
    return []


def _interrupted(frames: int, n: int, out: Path) -> KeyboardInterrupt:
    """The Ctrl-C a writer raises: how far it got and how to finish the folder."""
    return KeyboardInterrupt(
        f"stopped after {frames} of {n} frames; {out} is incomplete and keeps "
        f"{INCOMPLETE_MARKER} (write it again with --overwrite)"
    )
