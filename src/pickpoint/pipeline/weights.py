"""The default model shipped inside the package (trained by the project, docs/model-card.md)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from pickpoint.errors import FileFormatError

__all__ = ["DEFAULT_WEIGHTS", "default_weights"]

#: File name of the shipped StarBL-YOLO trained on pickpoint's synthetic scenes.
DEFAULT_WEIGHTS = "starbl-yolo-synth.pt"


def default_weights() -> Path:
    """Path of the shipped default checkpoint; error if the package was built without it."""
    path = Path(str(resources.files("pickpoint") / "weights" / DEFAULT_WEIGHTS))
    if not path.is_file():
        raise FileFormatError(
            f"{path}: the default model is not in this installation; reproduce it with "
            "`make default-model` (docs/model-card.md) or pass --model PATH"
        )
    return path
