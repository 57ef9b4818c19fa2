"""Training glue: trainers that pick the loss from the config and keep colour jitter for RGB-D.

- :class:`PickpointPoseTrainer` / :class:`PickpointDetectionTrainer` subclass Ultralytics'
  trainers. ``get_model`` builds :mod:`pickpoint.models.nets` models (loss selected by the YAML's
  ``kpt_loss``/``box_loss``) and refuses data whose channel count differs from the model's declared
  ``input_order``; ``build_dataset`` swaps Ultralytics' ``RandomHSV`` for :class:`ColourHSV`.
- Ultralytics 8.4's ``RandomHSV`` returns early for any image that is not 3-channel, so 4-channel
  training silently loses colour augmentation. :class:`ColourHSV` runs Ultralytics' own HSV jitter
  on channels 0..2 (B, G, R: cv2 reads an RGBA PNG as B, G, R, A and Ultralytics keeps that order
  for >3 channels; see ``pickpoint.rgbd``) and leaves channel 3 (depth) untouched.
- :class:`PickpointYOLO` is ``ultralytics.YOLO`` with those classes in its task map, packaged names
  accepted, and the paper's training recipe as defaults of :meth:`PickpointYOLO.train`.
"""

from __future__ import annotations

import contextlib
import copy
from pathlib import Path
from typing import Any

import numpy as np
from ultralytics import YOLO
from ultralytics.cfg import DEFAULT_CFG_DICT
from ultralytics.data.augment import Compose, RandomHSV
from ultralytics.models.yolo.detect import DetectionTrainer
from ultralytics.models.yolo.pose import PoseTrainer
from ultralytics.nn.tasks import guess_model_task, yaml_model_load
from ultralytics.utils import RANK

from pickpoint.errors import CheckpointError, ConfigError, FileFormatError, ShapeError
from pickpoint.models.factory import MODELS, cfg_path, load_cfg, resolve
from pickpoint.models.losses import check_loss_names
from pickpoint.models.nets import PickpointDetectionModel, PickpointPoseModel

__all__ = [
    "ColourHSV",
    "PickpointDetectionTrainer",
    "PickpointPoseTrainer",
    "PickpointYOLO",
    "check_data_channels",
    "install_colour_hsv",
]


class ColourHSV(RandomHSV):
    """Ultralytics' HSV jitter on the colour channels only: ``(H, W, 4)`` B, G, R, D images keep D.

    3-channel images are passed to ``RandomHSV`` unchanged; other channel counts are left alone.
    """

    def apply_image(
        self, labels: dict[str, Any], params: dict[str, Any] | None = None
    ) -> dict[str, Any]:
        img = labels["img"]
        if img.ndim != 3 or img.shape[-1] != 4:
            return super().apply_image(labels, params)
        colour = {"img": np.ascontiguousarray(img[..., :3])}
        super().apply_image(colour, params)
        img[..., :3] = colour["img"]
        return labels


def _swap_hsv(transforms: Any) -> int:
    """Replace every exact ``RandomHSV`` inside (nested) ``Compose`` objects; returns the count."""
    n = 0
    items = transforms.transforms if isinstance(transforms, Compose) else None
    if items is None:
        return 0
    for i, t in enumerate(items):
        if type(t) is RandomHSV:
            items[i] = ColourHSV(t.hgain, t.sgain, t.vgain)
            n += 1
        else:
            n += _swap_hsv(t)
            n += _swap_hsv(getattr(t, "pre_transform", None))
    return n


def install_colour_hsv(dataset: Any) -> Any:
    """Make ``dataset`` (an Ultralytics YOLODataset) use :class:`ColourHSV`, also after rebuilds.

    ``close_mosaic`` rebuilds the transforms near the end of training, so ``build_transforms`` of
    this dataset instance is wrapped as well.
    """
    build = dataset.build_transforms
    if getattr(build, "_pickpoint_hsv", False):
        return dataset

    def build_transforms(hyp: Any = None) -> Any:
        t = build(hyp)
        _swap_hsv(t)
        return t

    build_transforms._pickpoint_hsv = True  # type: ignore[attr-defined]
    dataset.build_transforms = build_transforms
    if getattr(dataset, "transforms", None) is not None:
        _swap_hsv(dataset.transforms)
    return dataset


def check_data_channels(cfg: Any, data: dict[str, Any]) -> None:
    """Raise :class:`ShapeError` when the model's input and ``data.yaml``'s channels differ."""
    order = cfg.get("input_order") if isinstance(cfg, dict) else None
    want = len(order) if order else None
    have = int(data.get("channels", 3))
    if want is not None and want != have:
        raise ShapeError(
            f"model expects {want}-channel input ({order}) but data.yaml "
            f"{data.get('yaml_file', '')!s} declares channels: {have}; set 'channels: {want}' in "
            f"data.yaml or build the model with create(..., channels={have})"
        )


class _PickpointTrainerMixin:
    """Shared ``get_model`` checks and the RGB-D colour jitter."""

    data: dict[str, Any]
    #: The in-memory model config of the PickpointYOLO that started training. Ultralytics builds a
    #: YAML-born model again from ``args.model`` (the file path), which would drop the scale,
    #: channel and loss choices made in Python; this dict is used instead of that path.
    model_cfg: dict[str, Any] | None = None

    def _cfg_dict(self, cfg: Any) -> Any:
        if isinstance(cfg, dict):
            return cfg
        if self.model_cfg is not None:
            return copy.deepcopy(self.model_cfg)
        return None if cfg is None else yaml_model_load(cfg)

    def build_dataset(self, img_path: str, mode: str = "train", batch: int | None = None):
        dataset = super().build_dataset(img_path, mode=mode, batch=batch)  # type: ignore[misc]
        # HSV jitter on channels 0..2 is colour jitter only for B, G, R (+ D); for other
        # encodings (ctd: L, a, b, N) Ultralytics' RandomHSV stays, which skips >3 channels.
        encoding = self.data.get("encoding", "bgrd")
        if mode == "train" and int(self.data.get("channels", 3)) == 4 and encoding == "bgrd":
            install_colour_hsv(dataset)
        return dataset


class PickpointPoseTrainer(_PickpointTrainerMixin, PoseTrainer):
    """PoseTrainer building :class:`PickpointPoseModel` (L1/OKS keypoints, MPDIoU/CIoU boxes)."""

    def get_model(
        self, cfg: Any = None, weights: Any = None, verbose: bool = True
    ) -> PickpointPoseModel:
        cfg = self._cfg_dict(cfg)
        check_data_channels(cfg, self.data)
        model = self.set_model_names_for_load(
            PickpointPoseModel(
                cfg,
                nc=self.data["nc"],
                ch=self.data["channels"],
                data_kpt_shape=self.data["kpt_shape"],
                verbose=verbose and RANK == -1,
            )
        )
        if weights:
            model.load(weights)
        return model


class PickpointDetectionTrainer(_PickpointTrainerMixin, DetectionTrainer):
    """DetectionTrainer building :class:`PickpointDetectionModel` (MPDIoU/CIoU box loss)."""

    def get_model(
        self, cfg: Any = None, weights: Any = None, verbose: bool = True
    ) -> PickpointDetectionModel:
        cfg = self._cfg_dict(cfg)
        check_data_channels(cfg, self.data)
        model = self.set_model_names_for_load(
            PickpointDetectionModel(
                cfg, nc=self.data["nc"], ch=self.data["channels"], verbose=verbose and RANK == -1
            )
        )
        if weights:
            model.load(weights)
        return model


_MODEL_SUFFIXES = (".pt", ".yaml", ".yml", ".onnx", ".torchscript", ".engine", ".xml", ".tflite")


class PickpointYOLO(YOLO):
    """``ultralytics.YOLO`` for pickpoint models.

    Accepts a packaged name (``"starbl-yolo"``), a model YAML or a checkpoint. Builds YAMLs with the
    declared input channels (stock ``YOLO(yaml)`` always builds 3-channel), trains with
    :class:`PickpointPoseTrainer` / :class:`PickpointDetectionTrainer`, and :meth:`train` takes the
    paper's recipe as defaults plus ``kpt_loss`` / ``box_loss``.

    Args:
        model: packaged name, YAML path or checkpoint path.
        scale, channels: see :func:`pickpoint.models.factory.load_cfg` (YAMLs only).
        trust_checkpoint: load a ``.pt`` with full trust (``weights_only=False``): code in the
            file runs. Default: restricted loading (:mod:`pickpoint.models.checkpoints`).
        cfg_overrides: top-level YAML keys to override (YAMLs only), e.g. ``kpt_loss="oks"``.
    """

    def __init__(
        self,
        model: str | Path = "starbl-yolo",
        task: str | None = None,
        verbose: bool = False,
        *,
        scale: str | None = None,
        channels: int | None = None,
        trust_checkpoint: bool = False,
        **cfg_overrides: Any,
    ) -> None:
        self._pp_build = {
            "name": None,
            "scale": scale,
            "channels": channels,
            "overrides": cfg_overrides,
        }
        self.card = None
        text = str(model)
        if not text.lower().endswith(_MODEL_SUFFIXES):
            self.card = resolve(text)
            self._pp_build["name"] = self.card.name
            model = cfg_path(self.card.name)
            task = task or self.card.task
        elif (
            text.lower().endswith((".yaml", ".yml"))
            and Path(text).stem in MODELS
            and not Path(text).is_file()
        ):
            self.card = resolve(Path(text).stem)
            self._pp_build["name"] = self.card.name
            model = cfg_path(self.card.name)
        elif text.lower().endswith(".pt") and not Path(text).is_file():
            why = "is not a file" if Path(text).exists() else "does not exist"
            raise CheckpointError(f"checkpoint {text} {why} (pickpoint never downloads weights)")
        if (scale or channels or cfg_overrides) and not str(model).lower().endswith(
            (".yaml", ".yml")
        ):
            raise ConfigError(
                "scale/channels/config overrides apply to model YAMLs, not to checkpoints"
            )
        from pickpoint.models.checkpoints import trust_checkpoints

        with trust_checkpoints(True) if trust_checkpoint else contextlib.nullcontext():
            super().__init__(model, task=task, verbose=verbose)

    @property
    def task_map(self) -> dict[str, dict[str, Any]]:
        """Ultralytics' task map with pickpoint's model and trainer classes for detect and pose."""
        tm = {k: dict(v) for k, v in super().task_map.items()}
        tm["pose"].update(model=PickpointPoseModel, trainer=PickpointPoseTrainer)
        tm["detect"].update(model=PickpointDetectionModel, trainer=PickpointDetectionTrainer)
        return tm

    def _new(
        self, cfg: str, task: str | None = None, model: Any = None, verbose: bool = False
    ) -> None:
        """``Model._new`` with :func:`load_cfg` (scale, channels) and the declared channels."""
        b = self._pp_build
        cfg_dict, card = load_cfg(b["name"] or cfg, scale=b["scale"], channels=b["channels"])
        cfg_dict.update(b["overrides"])
        check_loss_names(cfg_dict.get("kpt_loss", "oks"), cfg_dict.get("box_loss", "ciou"))
        self.card = card or self.card
        self.cfg = str(cfg)
        self.task = task or (card.task if card else guess_model_task(cfg_dict))
        if self.task not in ("pose", "detect"):
            raise ConfigError(f"pickpoint models are 'pose' or 'detect', {cfg} is {self.task!r}")
        self.model = self._smart_load("model")(
            cfg_dict, ch=cfg_dict["channels"], verbose=verbose and RANK == -1
        )
        self.overrides["model"] = self.cfg
        self.overrides["task"] = self.task
        self.model.args = {**DEFAULT_CFG_DICT, **self.overrides}
        self.model.task = self.task
        self.model_name = cfg

    def _check_data(self, data: Any) -> None:
        """:func:`pickpoint.models.datacheck.check_data_yaml` with this model's channels and
        input encoding (``input_encoding`` of its YAML, :mod:`pickpoint.rgbd.encodings`): a
        dataset of another encoding is refused, naming both."""
        from pickpoint.models.datacheck import check_data_yaml
        from pickpoint.rgbd.encodings import encoding_of_cfg

        if not str(data).lower().endswith((".yaml", ".yml")):
            raise FileFormatError(f"data config {data}: expected a data.yaml path")
        yaml = getattr(self.model, "yaml", None)
        want = yaml.get("channels") if isinstance(yaml, dict) else None
        name = self.card.name if self.card is not None else getattr(self, "model_name", None)
        encoding = (
            encoding_of_cfg(yaml, where=str(name or "model")) if isinstance(yaml, dict) else None
        )
        check_data_yaml(
            data,
            channels=int(want) if want else None,
            task=self.task,
            encoding=encoding,
            model=str(name) if name else None,
        )

    def val(self, validator: Any = None, **kwargs: Any):
        """Ultralytics ``val`` after :meth:`_check_data` of ``data`` (when given)."""
        if kwargs.get("data") is not None:
            self._check_data(kwargs["data"])
        return super().val(validator=validator, **kwargs)

    def train(self, trainer: Any = None, *, recipe: bool = True, **kwargs: Any):
        """Train with the paper's recipe as defaults (``recipe=False`` for Ultralytics' defaults).

        Extra keyword arguments: ``kpt_loss`` (``oks`` | ``l1``) and ``box_loss`` (``ciou`` |
        ``mpdiou``) override the model config; they are recorded in the checkpoint's ``yaml``.
        Everything else is an ordinary Ultralytics training argument.
        """
        kpt = kwargs.pop("kpt_loss", None)
        box = kwargs.pop("box_loss", None)
        yaml = self.model.yaml if hasattr(self.model, "yaml") else None
        if (kpt or box) and yaml is None:
            raise ConfigError("kpt_loss/box_loss need a PyTorch model with a YAML config")
        if kpt or box:
            k, bx = check_loss_names(
                kpt or yaml.get("kpt_loss", "oks"), box or yaml.get("box_loss", "ciou")
            )
            if kpt and self.task != "pose":
                raise ConfigError(
                    f"kpt_loss applies to pose models; this model's task is {self.task!r}"
                )
            if kpt:
                yaml["kpt_loss"] = k
            if box:
                yaml["box_loss"] = bx
        if recipe and self.card is not None:
            kwargs = {**self.card.recipe, **kwargs}
        data = kwargs.get("data")
        if data is not None and not kwargs.get("resume"):
            self._check_data(data)
        base = trainer or self._smart_load("trainer")
        cfg = copy.deepcopy(yaml) if yaml is not None and not self.ckpt else None

        def make_trainer(overrides: Any = None, _callbacks: Any = None):
            t = base(overrides=overrides, _callbacks=_callbacks)
            if cfg is not None and isinstance(t, _PickpointTrainerMixin):
                t.model_cfg = cfg
            return t

        return super().train(trainer=make_trainer, **kwargs)
