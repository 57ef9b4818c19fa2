"""Check a training ``data.yaml`` and its images before Ultralytics starts (docs/trust.md).

Ultralytics reports a missing folder, a malformed YAML or images of the wrong channel count
deep inside its dataloader - as a ``SyntaxError``, a ``FileNotFoundError`` or an index error
from a worker, after the model was built - and a ``data.yaml`` whose image folders are missing
but which carries a ``download:`` key makes it *run* that key as Python or shell code. pickpoint
checks the same things first and names the file, field and expected value:

* the file exists, is UTF-8 YAML and a mapping; ``train`` and ``val`` are present (strings or
  lists), ``names`` or ``nc`` consistent; ``kpt_shape`` ``[K, 2|3]`` for pose data;
* the dataset root is resolved as Ultralytics does (``path:``, else the YAML's folder; a relative
  ``path`` that does not exist is looked up under Ultralytics' ``DATASETS_DIR``) and every split
  folder / list file exists and holds images; the training split has label files;
* the folder is not an interrupted ``pickpoint synth`` / ``convert`` output
  (:func:`pickpoint.files.check_complete`);
* images have the declared ``channels``: for ``channels`` other than 1 and 3 Ultralytics reads
  them unchanged, so a 3-channel PNG in a ``channels: 4`` dataset would crash training. The
  channel count of a PNG is read from its header (no pixel decoding); other files are decoded
  once through pickpoint's bounded image reader;
* the dataset's input encoding (``encoding:``, written by ``pickpoint synth --encoding``) is the
  model's (:mod:`pickpoint.rgbd.encodings`): a ``ctd`` model is not trained on ``bgrd`` images.
  A ``data.yaml`` without ``encoding:`` (older datasets, other tools) is accepted when the
  channels agree. ``channels: 3`` on a 4-channel dataset makes Ultralytics read the first three
  channels only (``IMREAD_COLOR`` drops the fourth), so a ``bgrd`` dataset read that way is an
  ``rgb`` one (the RGB rows of seed 000 Table 1 train on it). 4-channel images whose marker
  names another encoding than the dataset's (or, without ``encoding:``, the model's) are refused.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from pickpoint.errors import ConfigError, FileFormatError, ShapeError
from pickpoint.files import check_complete, read_yaml

if TYPE_CHECKING:
    from pickpoint.rgbd.encodings import Encoding

__all__ = ["check_data_yaml", "image_channels"]

#: Image suffixes Ultralytics' dataloader accepts (``ultralytics.data.utils.IMG_FORMATS``).
_IMG = {".bmp", ".dng", ".jpeg", ".jpg", ".mpo", ".png", ".tif", ".tiff", ".webp", ".pfm",
        ".heic"}  # fmt: skip


def image_channels(path: Path) -> int:
    """Channels of ``path`` as ``cv2.imread(IMREAD_UNCHANGED)`` returns them.

    PNGs are answered from their header (:func:`pickpoint.rgbd.read_png_header`, no decoding);
    palette PNGs and other formats are decoded once through the bounded reader
    (:func:`pickpoint.rgbd.images.read_image`, which refuses decompression bombs).
    """
    return _image_info(path)[0]


def _image_info(path: Path) -> tuple[int, str | None]:
    """(channels, the encoding its pickpoint marker names explicitly or ``None``)."""
    import cv2

    from pickpoint.rgbd.encode import rgbd_png_marker
    from pickpoint.rgbd.images import read_image, read_png_header

    header = read_png_header(path)
    marker = rgbd_png_marker(path) if header is not None else None  # a few small reads
    named = marker.get("encoding") if marker is not None else None
    named = named if isinstance(named, str) else None
    if header is not None and header.color_type != 3:  # palette PNGs expand on decode
        return header.channels, named
    img = read_image(path, cv2.IMREAD_UNCHANGED, "training image")
    return (1 if img.ndim == 2 else int(img.shape[2])), named


def _dataset_encoding(doc: dict[str, Any], declared: int, path: Path) -> tuple[Any, Any]:
    """(the encoding ``encoding:`` names, the one Ultralytics' reading of ``channels`` gives);
    ``(None, None)`` without ``encoding:``."""
    from pickpoint.rgbd.encodings import encoding_names, get_encoding

    name = doc.get("encoding")
    if name is None:
        return None, None
    if not isinstance(name, str):
        raise ConfigError(f"{path}: field 'encoding' must be a string, got {name!r}")
    try:
        enc = get_encoding(name)
    except ConfigError:
        raise ConfigError(
            f"{path}: field 'encoding': unknown input encoding {name!r}; known encodings: "
            f"{', '.join(encoding_names())}"
        ) from None
    if declared == enc.channels:
        return enc, enc
    if declared == 3 and enc.channels == 4:  # IMREAD_COLOR keeps channels 0..2
        for other in map(get_encoding, encoding_names()):
            if other.channels == 3 and other.order == enc.order[:3]:
                return enc, other
    read = f" (Ultralytics would read {','.join(enc.order[:3])})" if declared == 3 else ""
    raise ConfigError(
        f"{path}: field 'encoding' is {enc.describe()}, {enc.channels} channels, but the data "
        f"declares channels: {declared}{read}, which is no registered encoding"
    )


def _mismatch(have: Encoding, want: Encoding, model: str | None) -> str:
    who = f"model {model}" if model else "the model"
    return (
        f"the dataset is encoded {have.describe()} but {who} takes {want.describe()}; "
        f"write it with pickpoint synth --encoding {want.name}"
    )


def _split_images(entry: str, root: Path, where: str) -> list[Path]:
    p = Path(entry)
    p = p if p.is_absolute() else (root / p)
    if not p.exists() and entry.startswith("../"):
        p = root / entry[3:]  # the same fallback as Ultralytics
    if not p.exists():
        raise FileFormatError(f"{where}: folder or file {p} does not exist")
    if p.is_dir():
        return sorted(q for q in p.rglob("*") if q.suffix.lower() in _IMG)
    if p.suffix.lower() == ".txt":
        out = []
        for line in p.read_text(encoding="utf-8", errors="replace").splitlines():
            line = line.strip()
            if line:
                q = Path(line)
                out.append(q if q.is_absolute() else (p.parent / q))
        return out
    if p.suffix.lower() in _IMG:
        return [p]
    raise FileFormatError(f"{where}: {p} is neither an image folder, an image nor a .txt list")


def _label_of(img: Path) -> Path:
    parts = list(img.parts)
    for i in range(len(parts) - 1, -1, -1):
        if parts[i] == "images":
            parts[i] = "labels"
            break
    return Path(*parts).with_suffix(".txt")


def check_data_yaml(
    data: str | Path,
    channels: int | None = None,
    task: str | None = None,
    encoding: str | Encoding | None = None,
    model: str | None = None,
) -> dict[str, Any]:
    """Validate an Ultralytics ``data.yaml`` and its images; return the parsed mapping.

    Args:
        data: path of the YAML.
        channels: channels the model takes; checked against ``channels:`` and the images.
        task: ``"pose"`` requires ``kpt_shape``.
        encoding: the input encoding the model takes (a name or an
            :class:`~pickpoint.rgbd.encodings.Encoding`); checked against ``encoding:`` and the
            images' markers. ``channels`` defaults to its channel count.
        model: the model's name, for messages.

    Raises:
        FileFormatError: missing/unparsable file, missing folders, no images or labels,
            an interrupted writer's output. ConfigError: a field of the wrong type or value;
            a dataset whose encoding differs from the model's (the message names both and the
            ``pickpoint synth --encoding`` that writes the right one).
        ShapeError: images whose channel count differs from the declared one, or a model whose
            channel count differs from the data's.

    Example:
        ``data.yaml: the dataset is encoded 'bgrd' (B,G,R,D) but model yolov7-tiny-ctd takes
        'ctd' (L,a,b,N); write it with pickpoint synth --encoding ctd``
    """
    want_enc = None
    if encoding is not None:
        from pickpoint.rgbd.encodings import get_encoding

        want_enc = get_encoding(encoding)
        channels = want_enc.channels if channels is None else channels
    path = Path(data)
    doc = read_yaml(path, "data config")
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: a data config must be a mapping, got {type(doc).__name__}")
    for key in ("train", "val"):
        if key not in doc:
            raise ConfigError(f"{path}: field {key!r} missing (train and val are required)")
    for key in ("path",):
        if doc.get(key) is not None and not isinstance(doc[key], str):
            raise ConfigError(f"{path}: field {key!r} must be a string, got {doc[key]!r}")
    for key in ("train", "val", "test"):
        v = doc.get(key)
        if v is not None and not (
            isinstance(v, str) or (isinstance(v, list) and all(isinstance(x, str) for x in v))
        ):
            raise ConfigError(f"{path}: field {key!r} must be a path or a list of paths, got {v!r}")
    names, nc = doc.get("names"), doc.get("nc")
    if names is None and nc is None:
        raise ConfigError(f"{path}: needs 'names' (list or mapping) or 'nc'")
    if names is not None and not isinstance(names, list | dict):
        raise ConfigError(f"{path}: field 'names' must be a list or mapping, got {names!r}")
    if nc is not None and (isinstance(nc, bool) or not isinstance(nc, int) or nc < 1):
        raise ConfigError(f"{path}: field 'nc' must be a positive integer, got {nc!r}")
    if names is not None and nc is not None and len(names) != nc:
        raise ConfigError(f"{path}: 'names' has {len(names)} entries but nc is {nc}")
    declared = doc.get("channels", 3)
    if isinstance(declared, bool) or not isinstance(declared, int) or declared < 1:
        raise ConfigError(f"{path}: field 'channels' must be a positive integer, got {declared!r}")
    stored_enc, data_enc = _dataset_encoding(doc, declared, path)
    if channels is not None and declared != channels:
        also = ""
        if data_enc is not None and want_enc is not None:
            also = "; " + _mismatch(data_enc, want_enc, model)
        raise ShapeError(
            f"{path}: the model takes {channels}-channel input but the data declares "
            f"channels: {declared}{also}"
        )
    if data_enc is not None and want_enc is not None and data_enc.name != want_enc.name:
        raise ConfigError(f"{path}: {_mismatch(data_enc, want_enc, model)}")
    # the encoding the images' markers must name (files without an explicit one pass)
    image_enc = stored_enc if stored_enc is not None else want_enc
    if task == "pose":
        kpt = doc.get("kpt_shape")
        if not (
            isinstance(kpt, list)
            and len(kpt) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in kpt)
            and kpt[0] >= 1
            and kpt[1] in (2, 3)
        ):
            raise ConfigError(
                f"{path}: pose data needs kpt_shape [K, 2|3] with K >= 1, got {kpt!r}"
            )
    root = Path(doc.get("path") or path.parent)
    if not root.is_absolute() and not root.exists():
        from ultralytics.utils import DATASETS_DIR

        root = (Path(DATASETS_DIR) / root).resolve()
    if not root.is_dir():
        raise FileFormatError(f"{path}: dataset root {root} (field 'path') does not exist")
    check_complete(root)
    for split in ("train", "val", "test"):
        entries = doc.get(split)
        if not entries:
            continue
        images: list[Path] = []
        for entry in [entries] if isinstance(entries, str) else entries:
            images += _split_images(entry, root, f"{path}: {split}")
        if not images:
            raise FileFormatError(f"{path}: split {split!r} ({entries}) holds no images")
        if split == "train" and not any(_label_of(p).is_file() for p in images):
            raise FileFormatError(
                f"{path}: split 'train' has {len(images)} images but no label files "
                f"(expected e.g. {_label_of(images[0])})"
            )
        if declared not in (1, 3):  # read unchanged by Ultralytics: the files must match
            for p in images:
                if not p.is_file():
                    raise FileFormatError(f"{path}: {split} lists {p}, which does not exist")
                have, named = _image_info(p)
                if have != declared:
                    raise ShapeError(
                        f"{p}: image has {have} channel(s) but {path} declares channels: "
                        f"{declared} (Ultralytics reads such images unchanged); write "
                        f"{declared}-channel images or fix 'channels'"
                    )
                if named is not None and image_enc is not None and named != image_enc.name:
                    whose = "the dataset's" if stored_enc is not None else "the model's"
                    raise ConfigError(
                        f"{p}: image is marked as encoding {named!r} but {whose} encoding is "
                        f"{image_enc.describe()} ({path}); write the dataset again with "
                        f"pickpoint synth --encoding {image_enc.name}"
                    )
    return doc
