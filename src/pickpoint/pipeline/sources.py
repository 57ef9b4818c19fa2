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


def _by_stem(files: list[Path], what: str, strip: str = "") -> dict[str, Path]:
    """``{stem: file}``; two files of one stem (``f0_color.png`` and ``f0_color.jpg``) would
    write the same result JSON and pair with one depth, so they are an error naming both."""
    out: dict[str, Path] = {}
    for p in sorted(files):
        stem = p.stem[: len(p.stem) - len(strip)] if strip else p.stem
        if stem in out:
            raise FileFormatError(
                f"two {what} files for frame {stem!r}: {out[stem]} and {p}; keep one (each frame "
                "needs a unique stem)"
            )
        out[stem] = p
    return out


def _files(folder: Path, exts: tuple[str, ...], suffix: str = "") -> list[Path]:
    return [
        p
        for p in folder.iterdir()
        if p.is_file() and p.suffix.lower() in exts and p.stem.endswith(suffix)
    ]


def discover(
    source: str | Path, depth: str | Path | None = None
) -> tuple[list[FrameSpec], Path | None]:
    """Frames of ``source`` in sorted order, and a rig file found beside them (or None).

    Raises:
        FileFormatError: ``source`` missing, no frames found, ``--depth`` with a folder, or
            two files of the same frame stem (``f0_color.png`` + ``f0_color.jpg``,
            ``color/f0.png`` + ``color/f0.jpg``, ``f0_depth.png`` + ``f0_depth.npy``), naming
            both.
    """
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
    if not src.is_dir():
        raise FileFormatError(f"{src}: source is neither a file nor a folder")
    rig = src / "rig.yaml" if (src / "rig.yaml").is_file() else None
    specs: list[FrameSpec] = []
    colors = _by_stem(_files(src, _IMG, "_color"), "colour", "_color")
    if colors:
        depths = _by_stem(_files(src, _DEPTH, "_depth"), "depth", "_depth")
        specs = [FrameSpec(stem, p, depths.get(stem)) for stem, p in colors.items()]
    elif (src / "color").is_dir() and (src / "depth").is_dir():
        colors = _by_stem(_files(src / "color", _IMG), "colour")
        depths = _by_stem(_files(src / "depth", _DEPTH), "depth")
        specs = [FrameSpec(stem, p, depths.get(stem)) for stem, p in colors.items()]
    if not specs:
        pngs = _by_stem(_files(src, (".png",)), "PNG")
        specs = [FrameSpec(stem, p) for stem, p in pngs.items()]
    if not specs:
        raise FileFormatError(
            f"{src}: no frames found (expected <stem>_color/<stem>_depth pairs, color/ + depth/ "
            "folders, or 4-channel PNGs)"
        )
    return specs, rig
