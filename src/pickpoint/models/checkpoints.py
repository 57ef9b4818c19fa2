"""Checkpoints load without running code from them, unless the user says they trust the file.

A PyTorch ``.pt`` file is a pickle: loaded with ``torch.load(weights_only=False)`` (what
Ultralytics does by default) it can run any code its author put in it, silently, before the
model works normally. pickpoint therefore switches Ultralytics' restricted loading on for every
checkpoint read in a process that imported pickpoint (docs/trust.md):

* :func:`make_restricted_loader` wraps ``ultralytics.nn.tasks.torch_safe_load`` (installed by
  :func:`pickpoint.models.registry.install`, the one hook into Ultralytics) so that its default
  is ``safe_only=True``: ``torch.load(weights_only=True)`` against the allow-list of Ultralytics'
  model classes plus pickpoint's own (registered with ``torch.serialization.add_safe_globals``).
  Every Ultralytics path that reads a ``.pt`` (``YOLO(path)``, ``load_checkpoint``, training
  resume, validation, export, ``AutoBackend``) goes through that function.
* A checkpoint that needs anything else is refused with :class:`CheckpointError` naming the file
  and the offending globals (``torch.serialization.get_unsafe_globals_in_checkpoint``, which
  only reads the pickle's opcodes; nothing in the file runs).
* Opt-in for files the user trusts: ``--trust-checkpoint`` on the CLI, the environment variable
  ``PICKPOINT_TRUST_CHECKPOINTS=1``, or :func:`trust_checkpoints` in Python. A trusted load is
  logged, once per file.
* :func:`load_checkpoint_dict` is pickpoint's own reader of checkpoint dicts (experiment resume,
  reports): the same restricted path.

Residual risk, stated: Ultralytics' ``strip_optimizer`` re-reads ``last.pt``/``best.pt`` with
``weights_only=False`` at the end of training; those are files the trainer has just written
itself in the same process.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import os
import pickle
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from pickpoint.errors import CheckpointError

__all__ = [
    "add_trust_argument",
    "with_trust",
    "TRUST_ENV",
    "CheckpointError",
    "is_trusted",
    "load_checkpoint_dict",
    "make_restricted_loader",
    "store_method_options",
    "trained_imgsz",
    "trust_checkpoints",
    "unsafe_globals",
]

#: Environment variable that trusts every checkpoint of the process (``1``/``true``/``yes``).
TRUST_ENV = "PICKPOINT_TRUST_CHECKPOINTS"

_TRUST: contextvars.ContextVar[bool] = contextvars.ContextVar("pickpoint_trust", default=False)
_WARNED: set[str] = set()


def is_trusted() -> bool:
    """Whether checkpoints load with full trust now (env variable or :func:`trust_checkpoints`)."""
    env = os.environ.get(TRUST_ENV, "").strip().lower()
    return _TRUST.get() or env in ("1", "true", "yes", "on")


@contextlib.contextmanager
def trust_checkpoints(enabled: bool = True) -> Iterator[None]:
    """Within the block, checkpoints load with ``weights_only=False``: code in them runs.

    Use only for files whose origin you trust (your own training runs).

    Example:
        >>> with trust_checkpoints():  # doctest: +SKIP
        ...     model = PickpointYOLO("old-run/best.pt")
    """
    token = _TRUST.set(bool(enabled))
    try:
        yield
    finally:
        _TRUST.reset(token)


def unsafe_globals(path: str | Path) -> list[str]:
    """Globals of a ``torch.save`` zip that are neither torch's defaults nor registered as safe.

    Reads the pickle's opcodes only (``torch.serialization.get_unsafe_globals_in_checkpoint``);
    nothing in the file runs. Empty for a file that is not a zip checkpoint.
    """
    import torch

    try:
        return sorted(torch.serialization.get_unsafe_globals_in_checkpoint(str(path)))
    except (ValueError, RuntimeError, OSError, pickle.UnpicklingError, zipfile.BadZipFile):
        return []


def _refusal(weight: Any, offending: list[str]) -> CheckpointError:
    more = f" and {len(offending) - 6} more" if len(offending) > 6 else ""
    shown = ", ".join(offending[:6]) + more
    return CheckpointError(
        f"{weight}: refused: the checkpoint references {shown}, which is not a model class "
        "known to Ultralytics or pickpoint; loading it could run code from the file. If you "
        f"trust where it comes from, pass --trust-checkpoint or set {TRUST_ENV}=1 "
        "(docs/trust.md)"
    )


def _first_line(exc: BaseException) -> str:
    text = str(exc).replace("ERROR ❌️", "").strip()
    return text.splitlines()[0].strip() if text else type(exc).__name__


def _precheck(weight: Any) -> None:
    """Refuse what is not a file or not a torch archive before torch or Ultralytics see it."""
    path = Path(str(weight))
    if not path.exists():
        raise CheckpointError(f"{weight}: checkpoint not found (pickpoint never downloads weights)")
    if not path.is_file():
        raise CheckpointError(f"{weight}: not a file (expected a .pt checkpoint)")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{weight}: empty file (expected a .pt checkpoint)")
    if not zipfile.is_zipfile(path):
        raise CheckpointError(
            f"{weight}: not a PyTorch checkpoint (expected the zip archive torch.save writes)"
        )


def _has_model(loaded: tuple[Any, Any], weight: Any) -> tuple[Any, Any]:
    """``loaded`` unchanged when its checkpoint dict holds a model (``ema`` or ``model``)."""
    from torch import nn

    ckpt = loaded[0]
    model = ckpt.get("ema") or ckpt.get("model") if isinstance(ckpt, dict) else None
    if not isinstance(model, nn.Module):
        keys = sorted(map(str, ckpt))[:8] if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(
            f"{weight}: holds no model (an Ultralytics checkpoint has 'model' or 'ema'; "
            f"found {keys})"
        )
    return loaded


def make_restricted_loader(original: Callable[..., Any]) -> Callable[..., Any]:
    """Ultralytics' ``torch_safe_load`` with restricted loading as the default.

    ``safe_only=None`` (what Ultralytics passes) means restricted unless :func:`is_trusted`;
    an explicit ``safe_only=False`` from a caller is honoured. Failures become
    :class:`CheckpointError` with the file name.
    """

    @functools.wraps(original)
    def torch_safe_load(weight: Any, safe_only: bool | None = None):
        if safe_only is None:
            safe_only = not is_trusted()
        _precheck(weight)
        if not safe_only:
            key = str(weight)
            if key not in _WARNED:
                _WARNED.add(key)
                from ultralytics.utils import LOGGER

                LOGGER.warning(f"pickpoint: loading {weight} with full trust (code in it runs)")
            try:
                return _has_model(original(weight, safe_only=False), weight)
            except TypeError as exc:
                raise CheckpointError(f"{weight}: {_first_line(exc)}") from exc
        try:
            return _has_model(original(weight, safe_only=True), weight)
        except CheckpointError:
            raise
        except (TypeError, pickle.UnpicklingError, ModuleNotFoundError, AttributeError) as exc:
            offending = unsafe_globals(weight)  # what is left after Ultralytics registered its own
            if offending:
                raise _refusal(weight, offending) from exc
            raise CheckpointError(f"{weight}: {_first_line(exc)}") from exc
        except (RuntimeError, EOFError, ValueError, OSError) as exc:
            why = _first_line(exc)
            raise CheckpointError(f"{weight}: not a loadable checkpoint ({why})") from exc

    torch_safe_load._pickpoint_restricted = True  # type: ignore[attr-defined]
    torch_safe_load._pickpoint_original = original  # type: ignore[attr-defined]
    return torch_safe_load


def load_checkpoint_dict(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint's dict through the restricted loader (never plain ``torch.load``).

    Raises:
        CheckpointError: missing, unreadable, or refused (see the module docstring).
    """
    from pickpoint.models.registry import install

    install()
    from ultralytics.nn import tasks

    ckpt, _ = tasks.torch_safe_load(str(path))
    if not isinstance(ckpt, dict):
        raise CheckpointError(f"{path}: expected an Ultralytics checkpoint dict, got {type(ckpt)}")
    return ckpt


def store_method_options(src: str | Path, dst: str | Path, method: str, options: dict) -> Path:
    """Write checkpoint ``src`` to ``dst`` with ``options`` merged into the model YAML's
    ``method_options`` and ``method`` set, in both the ``model`` and the ``ema`` network: a
    trained model's operating point, which the method reads as its defaults
    (``Method.carried_options``). ``src`` is read through the restricted loader."""
    import torch

    ckpt = load_checkpoint_dict(src)
    for key in ("model", "ema"):
        net = ckpt.get(key)
        if net is not None and isinstance(getattr(net, "yaml", None), dict):
            net.yaml["method_options"] = {**net.yaml.get("method_options", {}), **options}
            net.yaml["method"] = method  # weights trained before the YAML named its method
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, dst)
    return dst


def add_trust_argument(parser: Any) -> None:
    """Add ``--trust-checkpoint`` to an argparse sub-command (see :func:`with_trust`)."""
    parser.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="load .pt files with full trust: code inside them runs (only for files you made; "
        f"also {TRUST_ENV}=1; docs/trust.md)",
    )


def with_trust(handler: Callable[[Any], int]) -> Callable[[Any], int]:
    """A command handler that runs under :func:`trust_checkpoints` when ``--trust-checkpoint``."""

    @functools.wraps(handler)
    def run(args: Any) -> int:
        if getattr(args, "trust_checkpoint", False):
            with trust_checkpoints():
                return handler(args)
        return handler(args)

    return run


def trained_imgsz(model: Any, default: int = 640) -> int:
    """The input size a loaded Ultralytics model (or a wrapper with its ``ckpt``) was trained
    at: the checkpoint's ``train_args['imgsz']`` (first entry of a list), else ``default``."""
    ckpt = getattr(model, "ckpt", None) or {}
    args = ckpt.get("train_args") if isinstance(ckpt, dict) else None
    size = (args.get("imgsz") if isinstance(args, dict) else None) or default
    return int(size[0] if isinstance(size, list | tuple) else size)
