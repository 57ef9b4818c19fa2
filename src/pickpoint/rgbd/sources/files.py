"""Frames from files and folders, with their naming convention.

Accepted sources:

* a colour image with ``depth`` (16-bit PNG/TIFF or ``.npy``, millimetres);
* a folder of colour/depth pairs named ``<stem>_color.<ext>`` + ``<stem>_depth.<png|tif|tiff|npy>``
  (the layout of ``pickpoint synth``'s ``raw/`` folder), or ``color/<stem>.<ext>`` +
  ``depth/<stem>.<png|tif|tiff|npy>``; a synth dataset root (with ``raw/``) works too, and its
  ``raw/rig.yaml`` is the source's rig unless another is given;
* a 4-channel RGBA PNG written by :func:`pickpoint.rgbd.write_rgbd_png`, or a folder of them
  (e.g. a synth dataset's ``images/test``); depth for 3D is decoded from the 8-bit code.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from pickpoint.errors import FileFormatError
from pickpoint.rgbd.camera import CameraRig
from pickpoint.rgbd.images import PNG_SIGNATURE
from pickpoint.rgbd.sources.base import SourceItem

__all__ = ["FolderSource", "FrameSpec", "discover", "load_spec", "png_channels"]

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


def png_channels(path: Path) -> int | None:
    """Channels of a PNG from its IHDR colour type (1, 2, 3 or 4), None if not a PNG."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(26)
    except OSError:
        return None
    if len(head) < 26 or head[:8] != PNG_SIGNATURE or head[12:16] != b"IHDR":
        return None
    return {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}.get(head[25])


def load_spec(spec: FrameSpec, rig: CameraRig | None = None) -> Any:
    """The frame of ``spec``: colour + depth files, a 4-channel RGB-D PNG, or colour only (for
    RGB models; an RGB-D model refuses it)."""
    # looked up at call time, so that pickpoint.rgbd's readers can be swapped (tests do)
    from pickpoint.rgbd import RGBDFrame, read_color, read_rgbd_png

    if spec.depth is not None:
        return RGBDFrame.load(spec.color, spec.depth, rig, spec.frame_id)
    if png_channels(spec.color) == 4:
        return read_rgbd_png(spec.color)  # refuses an alpha channel that is not a depth code
    return read_color(spec.color)


class FolderSource:
    """Frames of an image file or folder (:func:`discover`), loaded lazily per item.

    Attributes:
        specs: the frames found, in sorted order.
        rig_path: the ``rig.yaml`` found beside the frames, or None.
        rig: the rig given, else the one in ``rig_path`` (read on first use), else None.
        T_base_camera: always None (files carry no hand-eye; pass ``--hand-eye``).
        stats: ``{"frames": n, "without_depth": k}``.

    Example:
        >>> src = FolderSource("runs/frames")  # doctest: +SKIP
        >>> [item.frame_id for item in src]  # doctest: +SKIP
        ['a', 'b']
    """

    T_base_camera = None

    def __init__(
        self,
        source: str | Path,
        depth: str | Path | None = None,
        rig: CameraRig | str | Path | None = None,
    ) -> None:
        self.specs, self.rig_path = discover(source, depth)
        self._rig_given = rig
        self._rig: CameraRig | None = None
        self._rig_read = False
        self.notes: list[str] = []
        self.stats = {
            "frames": len(self.specs),
            "without_depth": sum(s.depth is None for s in self.specs),
        }

    @property
    def rig(self) -> CameraRig | None:
        if not self._rig_read:
            given = self._rig_given
            if isinstance(given, CameraRig):
                self._rig = given
            elif given is not None or self.rig_path is not None:
                self._rig = CameraRig.load(given if given is not None else self.rig_path)
            self._rig_read = True
        return self._rig

    def __len__(self) -> int:
        return len(self.specs)

    def __iter__(self) -> Iterator[SourceItem]:
        rig = self.rig
        for spec in self.specs:
            yield SourceItem(
                spec.frame_id,
                str(spec.color),
                None,
                partial(load_spec, spec, rig),
                "no depth file for this frame" if spec.depth is None else None,
            )
