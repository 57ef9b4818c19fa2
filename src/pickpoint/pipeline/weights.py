"""The models shipped inside the package, trained by the project: StarBL-YOLO (seed 000, the
``default``; docs/model-card.md), YOLO-TMPPD (seed 001; docs/model-card-tmppd.md),
YOLOv7-tiny-CTD (seed 002; docs/model-card-ctd.md) and YOLO-SCM with its DeepLab v3+ branch
segmenter (seed 003; docs/model-card-scm.md)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from pickpoint.errors import FileFormatError

__all__ = ["DEFAULT_WEIGHTS", "SHIPPED_WEIGHTS", "default_weights"]

#: File name of the shipped StarBL-YOLO trained on pickpoint's synthetic scenes.
DEFAULT_WEIGHTS = "starbl-yolo-synth.pt"

#: method -> (shipped checkpoint, make target, model card) of each method with shipped weights.
SHIPPED_WEIGHTS: dict[str, tuple[str, str, str]] = {
    "starbl": (DEFAULT_WEIGHTS, "default-model", "docs/model-card.md"),
    "tmppd": ("yolo-tmppd-synth.pt", "tmppd-model", "docs/model-card-tmppd.md"),
    "ctd": ("yolov7-tiny-ctd-synth.pt", "ctd-model", "docs/model-card-ctd.md"),
    "scm": ("yolo-scm-synth.pt", "scm-model", "docs/model-card-scm.md"),
}


def default_weights(method: str | None = None) -> Path:
    """Path of the shipped checkpoint of ``method`` (``None``: the default StarBL-YOLO); error
    if the package was built without it or the method ships none."""
    method = method or "starbl"
    if method not in SHIPPED_WEIGHTS:
        raise FileFormatError(
            f"method {method!r} ships no trained model (shipped: {sorted(SHIPPED_WEIGHTS)}); "
            "pass --model PATH"
        )
    name, target, card = SHIPPED_WEIGHTS[method]
    path = Path(str(resources.files("pickpoint") / "weights" / name))
    if not path.is_file():
        raise FileFormatError(
            f"{path}: the shipped {method} model is not in this installation; reproduce it with "
            f"`make {target}` ({card}) or pass --model PATH"
        )
    return path
