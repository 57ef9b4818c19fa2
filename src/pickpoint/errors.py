"""One exception hierarchy for everything pickpoint rejects.

Every message names the file, field or value at fault and what was expected, so that a user can
fix the input without reading the source.
"""

from __future__ import annotations


class PickpointError(Exception):
    """Base class of all errors raised by pickpoint on bad input or configuration."""


class ShapeError(PickpointError, ValueError):
    """An array has the wrong shape, e.g. colour not (H, W, 3) or colour/depth sizes differ."""


class DTypeError(PickpointError, TypeError):
    """An array has a dtype pickpoint cannot interpret (e.g. depth neither uint16 nor float)."""


class DepthError(PickpointError, ValueError):
    """Depth content is unusable: all zero, NaN, or outside any sensible range."""


class CalibrationError(PickpointError, ValueError):
    """Camera intrinsics, extrinsics or rig files are inconsistent or malformed."""


class FileFormatError(PickpointError, OSError):
    """A file is missing, unreadable, or not in the expected format."""


class ConfigError(PickpointError, ValueError):
    """A configuration value (YAML, CLI argument, dataclass field) is out of range or unknown."""


class CheckpointError(FileFormatError):
    """A model checkpoint is unreadable, or refused because loading it could run code from it."""
