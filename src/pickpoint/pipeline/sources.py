"""Frame sources of ``pickpoint detect``: files and folders, with their naming convention.

Accepted ``SOURCE``:

* a colour image with ``--depth DEPTH`` (16-bit PNG/TIFF or ``.npy``, millimetres);
* a folder of colour/depth pairs named ``<stem>_color.<ext>`` + ``<stem>_depth.<png|tif|tiff|npy>``
  (the layout of ``pickpoint synth``'s ``raw/`` folder), or ``color/<stem>.<ext>`` +
  ``depth/<stem>.<png|tif|tiff|npy>``; a synth dataset root (with ``raw/``) works too, and its
  ``raw/rig.yaml`` is used when ``--rig`` is not given;
* a 4-channel RGBA PNG written by :func:`pickpoint.rgbd.write_rgbd_png`, or a folder of them
  (e.g. a synth dataset's ``images/test``); depth for 3D is decoded from the 8-bit code.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pickpoint.errors import FileFormatError

__all__ = ["FrameSpec", "discover"]

_IMG = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
_DEPTH = (".png", ".tif", ".tiff", ".npy")


@dataclass(frozen=True)
class FrameSpec:
    """One frame to load: colour + depth files, or a single 4-channel PNG (``depth`` None)."""

    frame_id: str
    color: Path
    depth: Path | None = None


def _find_depth(stem_path: Path) -> Path | None:
    for ext in _DEPTH:
        cand = stem_path.with_name(stem_path.name + ext)
        if cand.is_file():
            return cand
    return None


def discover(
    source: str | Path, depth: str | Path | None = None
) -> tuple[list[FrameSpec], Path | None]:
    """Frames of ``source`` in sorted order, and a rig file found beside them (or None)."""
    src = Path(source)
    if not src.exists():
        raise FileFormatError(f"{src}: source not found")
    if src.is_file():
        if depth is not None:
            return [FrameSpec(src.stem, src, Path(depth))], None
        return [FrameSpec(src.stem, src)], None
    if depth is not None:
        raise FileFormatError("--depth goes with a single colour image, not a folder")
    if (src / "raw").is_dir():
        src = src / "raw"
    rig = src / "rig.yaml" if (src / "rig.yaml").is_file() else None
    specs: list[FrameSpec] = []
    pairs = sorted(
        p for p in src.iterdir() if p.stem.endswith("_color") and p.suffix.lower() in _IMG
    )
    for p in pairs:
        stem = p.stem[: -len("_color")]
        specs.append(FrameSpec(stem, p, _find_depth(p.with_name(stem + "_depth"))))
    if not specs and (src / "color").is_dir() and (src / "depth").is_dir():
        for p in sorted((src / "color").iterdir()):
            if p.suffix.lower() in _IMG:
                specs.append(FrameSpec(p.stem, p, _find_depth(src / "depth" / p.stem)))
    if not specs:
        specs = [FrameSpec(p.stem, p) for p in sorted(src.iterdir()) if p.suffix.lower() == ".png"]
    if not specs:
        raise FileFormatError(
            f"{src}: no frames found (expected <stem>_color/<stem>_depth pairs, color/ + depth/ "
            "folders, or 4-channel PNGs)"
        )
    return specs, rig
