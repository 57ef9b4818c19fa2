"""Fitting a second look to a detector and choosing how it decides (docs/second-look.md).

:func:`fit_second_look` trains one (:mod:`pickpoint.eval.second_look_train`) and calibrates it;
:func:`recalibrate_second_look` keeps a checkpoint's trained second look and only calibrates
it again, on another labelled split (a user's own frames, or a decision added later). Both
score every decision of :func:`pickpoint.models.second_look.decide` on the calibration split at
its best threshold, beside the detector alone, and store the decision with the highest
pickable F1 (ties: the simpler one, in the order of ``DECISIONS``) with its threshold.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.eval.second_look_train import (
    FrameCandidates,
    choose_min_score,
    class_ids,
    collect,
    outputs_of,
    train,
)
from pickpoint.models.second_look import DECISIONS

__all__ = ["calibrate", "fit_second_look", "recalibrate_second_look"]


def calibrate(net: Any, calib: Sequence[FrameCandidates], window: int, ids: tuple[int, int]):
    """(decision, min_score, sweeps, best F1 per way) of ``net`` on the calibration frames;
    ``sweeps`` maps ``detector`` (no second look: the detector's own classes, scores and
    points) and each decision to its threshold sweep (:func:`choose_min_score` rows)."""
    outputs = outputs_of(net, calib, window)
    zero = [np.zeros_like(o) for o in outputs]  # no offsets: the detector's own points
    sweeps = {"detector": choose_min_score(zero, calib, decision="points", ids=ids)}
    for d in DECISIONS:
        sweeps[d] = choose_min_score(outputs, calib, decision=d, ids=ids)
    f1 = {k: max(r["F1"] for r in rows) for k, (_, rows) in sweeps.items()}
    decision = max(DECISIONS, key=lambda d: (f1[d], -DECISIONS.index(d)))
    return decision, sweeps[decision][0], sweeps, f1


def _load_detector(path: str):
    from pickpoint.models import PickpointYOLO

    det = PickpointYOLO(path)
    return det, int(det.model.yaml.get("channels", 3))


def _candidates(det, data_yaml: str, split_name: str, size: int, window: int,
                candidate_conf: float, channels: int, pickable_name: str, log,
                tta: str = "none"):  # fmt: skip
    from pickpoint.eval.dataset import load_split

    split = load_split(data_yaml, split_name)
    if not split.images:
        raise ConfigError(f"{data_yaml}: split {split_name!r} has no images")
    ids = class_ids(split.names, str(data_yaml), pickable_name)
    views = " and their mirrors" if tta == "flip" else ""
    log(f"second look: detector candidates on {len(split.images)} {split_name} images{views}")
    frames = collect(det, split, size, window, candidate_conf=candidate_conf,
                     channels=channels, pickable_id=ids[0], tta=tta)  # fmt: skip
    return frames, ids


def _write(detector_path, out, net, channels, window, decision, min_score, trained_on, report,
           log, f1, tta):  # fmt: skip
    from pickpoint.models.second_look_runtime import attach_second_look, make_state

    state = make_state(net, channels, window, min_score, decision, trained_on, tta)
    attach_second_look(detector_path, out, state)
    Path(out).with_suffix(".second-look.json").write_text(json.dumps(report, indent=2))
    ways = ", ".join(f"{k} {v:.3f}" for k, v in f1.items())
    log(f"second look: decision {decision}, min_score {min_score}, tta {tta}; calibration "
        f"pickable F1 {ways}; wrote {out}")  # fmt: skip


def fit_second_look(
    detector_path: str,
    data_yaml: str,
    out: str,
    train_split: str = "train",
    calib_split: str = "val",
    imgsz: int | None = None,
    window: int = 64,
    epochs: int = 15,
    candidate_conf: float = 0.05,
    seed: int = 0,
    log: Callable[[str], None] = print,
    pickable_name: str = "pickable",
    tta: str = "none",
) -> dict:
    """Train a second look for ``detector_path`` on ``train_split`` of ``data_yaml``, choose
    its decision and threshold on ``calib_split`` (module docstring) and write detector +
    second look to ``out``. The data's class named ``pickable_name`` is the pickable one;
    ``tta`` (:data:`~pickpoint.models.second_look.TTA_MODES`) is how the detector reads the
    frames, for training, calibration and later use. Returns the report (sweeps, choice,
    counts), also written as JSON beside ``out``."""
    from pickpoint.models.checkpoints import trained_imgsz
    from pickpoint.models.flip_views import check_tta

    check_tta(tta, "second look")
    det, channels = _load_detector(detector_path)
    size = imgsz or trained_imgsz(det)
    splits, ids = {}, (0, 1)
    for name in (train_split, calib_split):
        splits[name], ids = _candidates(det, data_yaml, name, size, window, candidate_conf,
                                        channels, pickable_name, log, tta)  # fmt: skip
    net = train(splits[train_split], window, epochs=epochs, seed=seed, log=log)
    decision, chosen, sweeps, f1 = calibrate(net, splits[calib_split], window, ids)
    where = Path(data_yaml)  # the set's folder and split, not this machine's path
    n_train = len(splits[train_split])
    trained_on = f"{where.parent.name}/{where.name}:{train_split} ({n_train} images)"
    report = {
        "detector": str(detector_path), "data": str(data_yaml), "imgsz": size,
        "window": window, "epochs": epochs, "candidate_conf": candidate_conf, "seed": seed,
        "tta": tta,
        "train_candidates": int(sum(len(f.label) for f in splits[train_split])),
        "calibrated_on": f"{where.parent.name}/{where.name}:{calib_split}",
        "decision": decision, "min_score": chosen, "best_f1": f1,
        "sweeps": {k: rows for k, (_, rows) in sweeps.items()},
    }  # fmt: skip
    _write(detector_path, out, net, channels, window, decision, chosen, trained_on, report,
           log, f1, tta)  # fmt: skip
    return report


def recalibrate_second_look(
    model_path: str,
    data_yaml: str,
    out: str,
    calib_split: str = "val",
    imgsz: int | None = None,
    candidate_conf: float = 0.05,
    log: Callable[[str], None] = print,
    pickable_name: str = "pickable",
    tta: str | None = None,
) -> dict:
    """Keep the trained second look of ``model_path``, choose its decision and threshold again
    on ``calib_split`` of ``data_yaml`` and write the model to ``out`` (report beside it);
    ``tta`` ``None`` keeps the stored way of reading frames, a mode changes it."""
    from pickpoint.models.checkpoints import trained_imgsz
    from pickpoint.models.flip_views import check_tta
    from pickpoint.models.second_look import read_state
    from pickpoint.models.second_look_runtime import SecondLook

    det, channels = _load_detector(model_path)
    state = read_state(getattr(det, "ckpt", None), str(model_path))
    if state is None:
        raise ConfigError(f"{model_path}: carries no second look to recalibrate (train one with "
                          "pickpoint second-look without --recalibrate)")  # fmt: skip
    window, size = int(state["window"]), imgsz or trained_imgsz(det)
    tta = check_tta(state["tta"] if tta is None else tta, "second look")
    calib, ids = _candidates(det, data_yaml, calib_split, size, window, candidate_conf,
                             channels, pickable_name, log, tta)  # fmt: skip
    net = SecondLook(state, "torch", str(model_path), ids[0]).net
    decision, chosen, sweeps, f1 = calibrate(net, calib, window, ids)
    where = Path(data_yaml)
    report = {
        "model": str(model_path), "data": str(data_yaml), "imgsz": size, "window": window,
        "candidate_conf": candidate_conf, "trained_on": state.get("trained_on", ""),
        "calibrated_on": f"{where.parent.name}/{where.name}:{calib_split}",
        "was": {"decision": state["decision"], "min_score": state["min_score"],
                "tta": state["tta"]},
        "tta": tta,
        "decision": decision, "min_score": chosen, "best_f1": f1,
        "sweeps": {k: rows for k, (_, rows) in sweeps.items()},
    }  # fmt: skip
    _write(model_path, out, net, channels, window, decision, chosen,
           str(state.get("trained_on", "")), report, log, f1, tta)  # fmt: skip
    return report
