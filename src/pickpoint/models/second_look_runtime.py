"""Running the second look (:mod:`pickpoint.models.second_look`) on PyTorch or ONNX Runtime.

:class:`SecondLook` is built from the state stored in a checkpoint. With ``backend="onnx"``
the network is exported once, in memory, through ``torch.onnx.export`` and run by ONNX Runtime,
so the per-frame path of the ONNX pipeline touches no torch (docs/backends.md); ``"torch"``
runs the module itself. Both give the same outputs (tested to 1e-4).
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import CheckpointError
from pickpoint.models.second_look import (
    NUM_FEATURES,
    STATE_VERSION,
    Candidates,
    build_net,
    candidate_features,
    crop_windows,
)

__all__ = ["SecondLook", "attach_second_look", "make_state"]


def make_state(
    net: Any,
    channels: int,
    window: int,
    min_score: float,
    decision: str,
    trained_on: str = "",
    tta: str = "none",
) -> dict[str, Any]:
    """The dict stored in a checkpoint under ``CHECKPOINT_KEY``: plain tensors and numbers
    (loadable with ``torch.load(weights_only=True)``); ``tta`` as in
    :data:`~pickpoint.models.second_look.TTA_MODES`."""
    return {
        "tta": str(tta),
        "version": STATE_VERSION,
        "window": int(window),
        "channels": int(channels),
        "min_score": float(min_score),
        "decision": str(decision),
        "trained_on": str(trained_on),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
    }  # fmt: skip


class SecondLook:
    """The second-look network of one checkpoint, ready to run on frames.

    Args:
        state: the checkpoint's second-look dict (:func:`make_state`).
        backend: ``"torch"`` or ``"onnx"``.
        source: the checkpoint's name, for errors.
        pickable_id: the detector's pickable class id (one of the candidates' features).
    """

    def __init__(
        self, state: dict[str, Any], backend: str = "torch", source: str = "", pickable_id: int = 0
    ) -> None:
        self.pickable_id = int(pickable_id)
        self.window = int(state["window"])
        self.channels = int(state["channels"])
        self.min_score = float(state["min_score"])
        self.decision = str(state["decision"])
        #: how the detector read the frames it was calibrated on (``"none"`` or ``"flip"``)
        self.tta = str(state.get("tta", "none"))
        self.trained_on = str(state.get("trained_on", ""))
        self.backend = backend
        net = build_net(self.channels, self.window)
        try:
            net.load_state_dict(state["state_dict"])
        except (RuntimeError, KeyError, TypeError) as exc:
            first = str(exc).strip().splitlines()[0]
            raise CheckpointError(f"{source}: the second look's weights do not fit its network "
                                  f"({first})") from None  # fmt: skip
        self.net = net.eval()
        self._session = self._onnx_session() if backend == "onnx" else None

    def _onnx_session(self):
        import onnxruntime as ort
        import torch

        crops = torch.zeros(2, self.channels, self.window, self.window)
        feats = torch.zeros(2, NUM_FEATURES)
        buf = io.BytesIO()
        axes = {"crops": {0: "n"}, "features": {0: "n"}, "out": {0: "n"}}
        with warnings.catch_warnings():  # the TorchScript exporter's deprecation notices
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(self.net, (crops, feats), buf, input_names=["crops", "features"],
                              output_names=["out"], dynamic_axes=axes, opset_version=17,
                              dynamo=False)  # fmt: skip
        opts = ort.SessionOptions()
        opts.log_severity_level = 3
        return ort.InferenceSession(buf.getvalue(), opts, providers=["CPUExecutionProvider"])

    def __call__(self, image: np.ndarray, cand: Candidates) -> np.ndarray:
        """(N, 5) float32 outputs (3 logits, 2 offsets) for the candidates of one frame;
        ``image`` is the (H, W, C) uint8 network input at full resolution."""
        if image.shape[2] != self.channels:
            raise CheckpointError(f"second look takes {self.channels} channels, the frame has "
                                  f"{image.shape[2]}")  # fmt: skip
        if len(cand) == 0:
            return np.zeros((0, 5), np.float32)
        crops = crop_windows(image, cand.point, self.window)
        feats = candidate_features(cand, image.shape[:2], self.pickable_id)
        if self._session is not None:
            return self._session.run(None, {"crops": crops, "features": feats})[0]
        import torch

        with torch.inference_mode():
            return self.net(torch.from_numpy(crops), torch.from_numpy(feats)).numpy()


def attach_second_look(src: str | Path, dst: str | Path, state: dict[str, Any]) -> Path:
    """Write checkpoint ``src`` (read through the restricted loader) to ``dst`` with ``state``
    stored under ``CHECKPOINT_KEY``; an earlier second look is replaced."""
    import torch

    from pickpoint.models.checkpoints import load_checkpoint_dict
    from pickpoint.models.second_look import CHECKPOINT_KEY, read_state

    ckpt = load_checkpoint_dict(src)
    ckpt[CHECKPOINT_KEY] = state
    read_state(ckpt, str(dst))  # refuse an incomplete state before writing it
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".tmp")
    torch.save(ckpt, tmp)
    tmp.replace(dst)
    return dst
