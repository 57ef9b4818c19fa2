"""Seed 003 branch segmentation end to end: seg.yaml checks, training, checkpoints, CLI."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from pickpoint.cli import main
from pickpoint.errors import CheckpointError, ConfigError, FileFormatError, ShapeError
from pickpoint.eval.segmentation import segmentation_iou
from pickpoint.models.segmentation import train as train_mod
from pickpoint.models.segmentation.checkpoint import read_checkpoint, save_checkpoint
from pickpoint.models.segmentation.data import (
    augment,
    check_split,
    letterbox,
    list_samples,
    load_seg_yaml,
)
from pickpoint.models.segmentation.predict import load_segmenter, validate_segmentation
from pickpoint.models.segmentation.train import train_segmentation

SEG_YAML = """\
path: .
train: images/train
val: images/val
test: images/val
masks: masks
names: {0: background, 1: branch}
ignore_index: 255
"""
#: Recipe of the tiny training runs (lr0 above the paper's 0.01 so that 2 epochs learn a line).
TINY = {"epochs": 2, "imgsz": 64, "batch": 2, "lr0": 0.05, "seed": 0}


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One intra-op thread: faster than two on these tiny tensors, and far faster (about 10x
    measured) when the 2-core CPU is shared with other jobs."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def make_dataset(root: Path, n_train: int = 4, n_val: int = 2, size: int = 64) -> Path:
    """A drawn line "branch" (class 1, green) on dark noise (class 0), 255 in one corner."""
    rng = np.random.default_rng(0)
    for split, n in (("train", n_train), ("val", n_val)):
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "masks" / split).mkdir(parents=True, exist_ok=True)
        for i in range(n):
            img = rng.integers(0, 120, (size, size, 3), dtype=np.uint8)
            mask = np.zeros((size, size), np.uint8)
            x0, x1 = (int(v) for v in rng.integers(8, size - 8, 2))
            cv2.line(mask, (x0, 0), (x1, size - 1), 1, 5)
            img[mask == 1] = (40, 200, 90)  # BGR on disk
            mask[:4, :4] = 255
            cv2.imwrite(str(root / "images" / split / f"{i:03d}.png"), img)
            cv2.imwrite(str(root / "masks" / split / f"{i:03d}.png"), mask)
    (root / "seg.yaml").write_text(SEG_YAML)
    return root / "seg.yaml"


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("seg"))


@pytest.fixture(scope="module")
def trained(one_thread, data, tmp_path_factory):
    project = tmp_path_factory.mktemp("runs")
    return train_segmentation(data, "resnet-focal", project=str(project), verbose=False, **TINY)


# --- dataset -------------------------------------------------------------------------------


def test_seg_yaml_is_parsed(data):
    cfg = load_seg_yaml(data)
    assert cfg.names == ("background", "branch") and cfg.num_classes == 2
    assert cfg.ignore_index == 255
    assert cfg.masks["val"] == data.parent / "masks" / "val"
    samples = list_samples(cfg, "train")
    assert [s[0].name for s in samples] == ["000.png", "001.png", "002.png", "003.png"]
    assert samples[0][1] == data.parent / "masks" / "train" / "000.png"


def _edit(tmp_path: Path, text: str) -> Path:
    root = tmp_path / "ds"
    if not root.exists():
        make_dataset(root, 2, 1, 32)
    (root / "seg.yaml").write_text(text)
    return root / "seg.yaml"


@pytest.mark.parametrize(
    ("yaml_text", "error", "message"),
    [
        (SEG_YAML.replace("masks: masks\n", ""), ConfigError, r"missing key\(s\) masks"),
        (SEG_YAML.replace("masks:", "mask:"), ConfigError, r"unknown keys \['mask'\]; allowed"),
        (SEG_YAML.replace("val: images/val", "val: images/valid"), FileFormatError,
         r"'val' folder .*images/valid does not exist"),
        (SEG_YAML.replace("{0: background, 1: branch}", "{0: bg, 2: branch}"), ConfigError,
         r"'names' must number the classes 0..1 without gaps; got \[0, 2\]"),
        (SEG_YAML.replace("{0: background, 1: branch}", "[branch]"), ConfigError,
         "needs at least 2 classes"),
        (SEG_YAML.replace("ignore_index: 255", "ignore_index: 1"), ConfigError,
         r"'ignore_index' 1 is a class index \(names has 2 classes\)"),
        (SEG_YAML.replace("ignore_index: 255", "ignore_index: 300"), ConfigError,
         "'ignore_index' must be an integer 0..255, got 300"),
        ("- a list\n", ConfigError, "expected a mapping"),
    ],
)  # fmt: skip
def test_seg_yaml_refusals(tmp_path, yaml_text, error, message):
    path = _edit(tmp_path, yaml_text)
    with pytest.raises(error, match=message) as info:
        load_seg_yaml(path)
    assert str(path) in str(info.value)


def test_sample_refusals_name_the_file(tmp_path):
    path = _edit(tmp_path, SEG_YAML)
    root = path.parent
    cfg = load_seg_yaml(path)
    with pytest.raises(ConfigError, match=r"has no 'holdout' split \(it has train, val, test\)"):
        list_samples(cfg, "holdout")
    mask = root / "masks" / "train" / "001.png"
    cv2.imwrite(str(mask), np.zeros((16, 32), np.uint8))
    with pytest.raises(ShapeError, match=r"001.png: mask is 32x16 but its image .*001.png is "
                       r"32x32 \(width x height\)"):  # fmt: skip
        check_split(cfg, "train")
    bad = np.zeros((32, 32), np.uint8)
    bad[0, :3] = 7
    cv2.imwrite(str(mask), bad)
    with pytest.raises(ConfigError, match=r"001.png: mask values \[7\] at 3 pixels are neither a "
                       r"class \(0..1\) nor ignore_index 255"):  # fmt: skip
        check_split(cfg, "train")
    cv2.imwrite(str(mask), np.zeros((32, 32, 3), np.uint8))
    with pytest.raises(ShapeError, match="mask must be a single-channel uint8 PNG"):
        check_split(cfg, "train")
    mask.unlink()
    with pytest.raises(FileFormatError, match=r"train/001.png: no mask \(expected .*masks/train/"
                       r"001.png\)"):  # fmt: skip
        list_samples(cfg, "train")
    # the CLI reports it as one line and exit code 2, before any model is built
    code = main(["train-seg", "--data", str(path), "--model", "resnet-focal", "--project",
                 str(tmp_path / "runs"), "--quiet"])  # fmt: skip
    assert code == 2 and not (tmp_path / "runs").exists()


def test_augment_is_seeded_and_keeps_image_and_mask_aligned():
    rgb = np.zeros((40, 64, 3), np.uint8)
    mask = np.zeros((40, 64), np.uint8)
    mask[:, 20:30] = 1
    rgb[mask == 1] = (0, 255, 0)
    a = augment(rgb, mask, 64, np.random.default_rng([0, 0, 1]), jitter=0)
    b = augment(rgb, mask, 64, np.random.default_rng([0, 0, 1]), jitter=0)
    c = augment(rgb, mask, 64, np.random.default_rng([0, 0, 2]), jitter=0)
    assert a[0].tobytes() == b[0].tobytes() and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])
    for x, t in (a, c):
        assert x.shape == (3, 64, 64) and x.dtype == np.float32 and t.shape == (64, 64)
        assert set(np.unique(t)) <= {0, 1, 255}
        green = x[1] > 1.0  # normalised G of pure green is (1 - 0.456) / 0.224 = 2.43
        assert np.mean(green[t == 1]) > 0.9 and np.mean(green[t == 0]) < 0.1


def test_letterbox_keeps_aspect_and_pads_with_the_mean():
    rgb = np.full((32, 64, 3), 200, np.uint8)
    x, (h, w) = letterbox(rgb, 64)
    assert x.shape == (3, 64, 64) and (h, w) == (32, 64)
    assert np.all(x[:, 32:] == 0) and np.all(x[:, :32] > 0)


# --- training, validation, prediction --------------------------------------------------------


def test_run_folder(trained):
    run = trained.run_dir
    assert (run / "args.yaml").is_file() and trained.best.is_file() and trained.last.is_file()
    with (run / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["epoch"] for r in rows] == ["1", "2"]
    assert list(rows[0]) == ["epoch", "train_loss", "lr", "val_miou", "val_fwiou",
                             "iou_background", "iou_branch", "seconds"]  # fmt: skip
    # lr of each epoch's last iteration by Formula 16: 2 epochs x 2 iterations, iter 1 and 3
    assert float(rows[0]["lr"]) == pytest.approx(0.05 * (1 - 1 / 4) ** 0.9, rel=1e-5)
    assert float(rows[1]["lr"]) == pytest.approx(0.05 * (1 - 3 / 4) ** 0.9, rel=1e-5)
    assert float(rows[-1]["val_miou"]) == pytest.approx(trained.metrics["miou"], rel=1e-5)
    ckpt = read_checkpoint(trained.best)
    assert ckpt["epoch"] in (1, 2) and ckpt["best_fitness"] == pytest.approx(trained.best_miou)
    assert ckpt["names"] == ["background", "branch"] and ckpt["backbone"] == "resnet18"
    assert "optimizer" not in ckpt and "optimizer" in read_checkpoint(trained.last)
    assert trained.metrics["iou"][1] > 0.1  # the line was learnt at least somewhat


def test_val_seg_miou_equals_hand_computed(trained, data, tmp_path, capsys):
    code = main(["val-seg", "--model", str(trained.best), "--data", str(data), "--split",
                 "test", "--project", str(tmp_path)])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    report = json.loads((tmp_path / "val" / "metrics.json").read_text())
    assert f"mIoU        {report['miou']:.4f}" in out
    seg = load_segmenter(trained.best, num_classes=2)
    gts, preds = [], []
    for name in ("000.png", "001.png"):
        rgb = cv2.cvtColor(cv2.imread(str(data.parent / "images/val" / name)), cv2.COLOR_BGR2RGB)
        gts.append(cv2.imread(str(data.parent / "masks/val" / name), cv2.IMREAD_UNCHANGED))
        preds.append(seg.predict(rgb))
    gt, pred = np.stack(gts), np.stack(preds)
    keep = gt != 255
    hand = [np.sum((gt == c) & (pred == c) & keep) / np.sum(((gt == c) | (pred == c)) & keep)
            for c in (0, 1)]  # fmt: skip
    assert report["iou"] == pytest.approx(hand, abs=1e-12)
    assert report["miou"] == pytest.approx(np.mean(hand), abs=1e-12)
    ref = segmentation_iou(gt, pred, 2, 255)
    assert report["miou"] == pytest.approx(ref["miou"], abs=1e-12)
    assert report["fwiou"] == pytest.approx(ref["fwiou"], abs=1e-12)
    assert report["images"] == 2 and report["pixels"] == int(keep.sum())


def test_predict_seg_writes_masks_and_overlays(trained, data, tmp_path):
    source = data.parent / "images" / "val"
    assert main(["predict-seg", "--model", str(trained.best), "--source", str(source), "--out",
                 str(tmp_path / "pred"), "--quiet"]) == 0  # fmt: skip
    seg = load_segmenter(trained.best)
    rgb = cv2.cvtColor(cv2.imread(str(source / "001.png")), cv2.COLOR_BGR2RGB)
    written = cv2.imread(str(tmp_path / "pred" / "masks" / "001.png"), cv2.IMREAD_UNCHANGED)
    assert written.dtype == np.uint8 and np.array_equal(written, seg.predict(rgb))
    assert cv2.imread(str(tmp_path / "pred" / "overlays" / "001.png")).shape == (64, 64, 3)


def test_segmenter_api(trained):
    seg = load_segmenter(trained.best)
    assert (seg.variant, seg.num_classes, seg.names) == ("resnet-focal", 2, ["background",
                                                                           "branch"])  # fmt: skip
    rng = np.random.default_rng(1)
    images = [rng.integers(0, 255, (50, 70, 3), dtype=np.uint8),
              rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)]  # fmt: skip
    masks = seg.predict(images, batch=2)
    assert [m.shape for m in masks] == [(50, 70), (64, 64)] and masks[0].dtype == np.uint8
    assert np.array_equal(masks[0], seg.predict(images[0]))  # batched == one by one
    proba = seg.predict_proba(images[0])
    assert proba.shape == (2, 50, 70) and np.allclose(proba.sum(0), 1, atol=1e-5)
    assert np.array_equal(proba.argmax(0), masks[0])
    with pytest.raises(TypeError, match=r"image: expected uint8 RGB, got float32"):
        seg.predict(images[0].astype(np.float32))
    with pytest.raises(ShapeError, match=r"image 0: expected shape \(H, W, 3\)"):
        seg.predict([images[0][..., 0]])


def test_save_load_round_trip_gives_identical_predictions(trained, tmp_path):
    seg = load_segmenter(trained.best)
    copy = save_checkpoint(tmp_path / "copy.pt", read_checkpoint(trained.best))
    again = load_segmenter(copy)
    rgb = np.random.default_rng(2).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    assert np.array_equal(seg.predict_proba(rgb), again.predict_proba(rgb))
    state = {k: v.clone() for k, v in seg.model.state_dict().items()}
    for key, value in again.model.state_dict().items():
        assert torch.equal(value, state[key])


def test_stripped_checkpoint_is_float16_and_predicts_the_same(trained, tmp_path):
    from pickpoint.models.segmentation.checkpoint import strip_checkpoint

    last = trained.best.parent / "last.pt"
    small = strip_checkpoint(last, tmp_path / "ship.pt")
    ckpt = read_checkpoint(small)
    assert "optimizer" not in ckpt and "optimizer" in read_checkpoint(last)
    floats = [v for v in ckpt["state_dict"].values() if v.is_floating_point()]
    assert floats and all(v.dtype == torch.float16 for v in floats)
    assert small.stat().st_size < 0.6 * last.stat().st_size
    rgb = np.random.default_rng(3).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    full, half = load_segmenter(last), load_segmenter(small)
    assert next(half.model.parameters()).dtype == torch.float32
    np.testing.assert_allclose(half.predict_proba(rgb), full.predict_proba(rgb), atol=2e-2)


# --- checkpoint refusals --------------------------------------------------------------------


def test_wrong_class_count_refused(trained):
    with pytest.raises(CheckpointError) as info:
        load_segmenter(trained.best, num_classes=3)
    assert str(info.value) == (
        f"{trained.best}: the checkpoint has 2 classes (background, branch) but 3 were expected"
    )


class _Payload:
    def __reduce__(self):
        import os

        return (os.system, ("touch pickpoint-seg-payload-ran",))


def test_pickled_custom_object_refused(trained, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ckpt = read_checkpoint(trained.best)
    ckpt["extra"] = _Payload()
    torch.save(ckpt, tmp_path / "evil.pt")
    with pytest.raises(
        CheckpointError,
        match=r"evil.pt: refused: the checkpoint references "
        r"(posix|nt).system; a pickpoint segmentation checkpoint holds only",
    ):
        load_segmenter(tmp_path / "evil.pt")  # fmt: skip
    assert not (tmp_path / "pickpoint-seg-payload-ran").exists()


def test_other_checkpoints_refused(trained, tmp_path):
    torch.save({"model": torch.zeros(2)}, tmp_path / "plain.pt")
    with pytest.raises(
        CheckpointError,
        match=r"plain.pt: not a pickpoint segmentation "
        r"checkpoint \(expected a dict with format 'pickpoint-segmentation'",
    ):
        load_segmenter(tmp_path / "plain.pt")  # fmt: skip
    ckpt = read_checkpoint(trained.best)
    torch.save({**ckpt, "variant": "unet"}, tmp_path / "unet.pt")
    with pytest.raises(CheckpointError, match=r"unknown segmentation variant 'unet'"):
        load_segmenter(tmp_path / "unet.pt")
    torch.save({k: v for k, v in ckpt.items() if k != "imgsz"}, tmp_path / "short.pt")
    with pytest.raises(CheckpointError, match=r"short.pt: segmentation checkpoint lacks imgsz"):
        load_segmenter(tmp_path / "short.pt")
    torch.save({**ckpt, "backbone": "resnet34"}, tmp_path / "mismatch.pt")
    with pytest.raises(CheckpointError, match=r"weights do not fit a resnet-focal \(resnet34\)"):
        load_segmenter(tmp_path / "mismatch.pt")
    (tmp_path / "text.pt").write_text("not a checkpoint")
    with pytest.raises(CheckpointError, match="text.pt: not a PyTorch checkpoint"):
        load_segmenter(tmp_path / "text.pt")
    with pytest.raises(CheckpointError, match="missing.pt: segmentation checkpoint not found"):
        load_segmenter(tmp_path / "missing.pt")
    with pytest.raises(CheckpointError, match="cannot resume from it"):
        train_segmentation(resume=trained.best)  # best.pt has no optimizer state


# --- resume ----------------------------------------------------------------------------------


def test_resume_continues_from_the_right_epoch(data, trained, tmp_path, monkeypatch):
    original = train_mod._write_results

    def stop_after_first_epoch(path, history):
        original(path, history)
        if len(history) == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(train_mod, "_write_results", stop_after_first_epoch)
    with pytest.raises(KeyboardInterrupt, match=r"holds 1 finished epoch\(s\); continue with "
                       r"pickpoint train-seg --resume"):  # fmt: skip
        train_segmentation(data, "resnet-focal", project=str(tmp_path), verbose=False, **TINY)
    monkeypatch.setattr(train_mod, "_write_results", original)
    run = tmp_path / "train"
    assert read_checkpoint(run / "weights" / "last.pt")["epoch"] == 1
    assert main(["train-seg", "--resume", str(run), "--quiet"]) == 0
    with (run / "results.csv").open() as f:
        assert [r["epoch"] for r in csv.DictReader(f)] == ["1", "2"]
    resumed, straight = read_checkpoint(run / "weights" / "last.pt"), read_checkpoint(trained.last)
    assert resumed["epoch"] == 2 and resumed["iteration"] == straight["iteration"] == 4
    for key, value in straight["state_dict"].items():  # deterministic: same bytes as straight
        assert torch.equal(resumed["state_dict"][key], value), key
    with pytest.raises(ConfigError, match=r"only device and workers may be given anew\); got "
                       r"epochs"):  # fmt: skip
        train_segmentation(resume=run, epochs=5)
    with pytest.raises(ConfigError, match="the run already finished its 2 epochs"):
        train_segmentation(resume=run / "weights" / "last.pt")


def test_validate_refuses_a_dataset_with_other_classes(trained, tmp_path):
    path = _edit(tmp_path, SEG_YAML.replace("1: branch}", "1: branch, 2: leaf}"))
    with pytest.raises(ConfigError, match=r"the dataset has 3 classes .* but the model has 2"):
        validate_segmentation(trained.best, path)


# --- CLI ----------------------------------------------------------------------------------


def test_cli_help(capsys):
    for command in ("train-seg", "val-seg", "predict-seg"):
        with pytest.raises(SystemExit) as info:
            main([command, "--help"])
        assert info.value.code == 0
    out = capsys.readouterr().out
    assert "Formula 16" in out and "--resume" in out and "resdense-focal" in out


def test_train_seg_argument_errors(tmp_path, capsys):
    assert main(["train-seg", "--model", "resnet-focal"]) == 2
    assert "--data is required" in capsys.readouterr().err
    path = make_dataset(tmp_path / "ds", 2, 1, 32)
    assert main(["train-seg", "--data", str(path), "--imgsz", "40", "--quiet"]) == 2
    assert "imgsz must be a multiple of 16, got 40" in capsys.readouterr().err


def test_initial_weights_start_a_fine_tune_and_other_variants_are_refused(trained, data,
                                                                          tmp_path):  # fmt: skip
    """With a vanishing learning rate a fine-tune from ``best.pt`` keeps its parameters (the
    BatchNorm statistics move on in training mode, so predictions are not compared)."""
    kw = {**TINY, "epochs": 1, "lr0": 1e-12, "momentum": 0.0, "weight_decay": 0.0}
    ft = train_segmentation(data, "resnet-focal", weights=str(trained.best),
                            project=str(tmp_path), name="ft", verbose=False, **kw)  # fmt: skip
    start = dict(load_segmenter(trained.best).model.named_parameters())
    for name, value in load_segmenter(ft.last).model.named_parameters():
        torch.testing.assert_close(value, start[name], atol=1e-6, rtol=0)
    scratch = dict(load_segmenter(train_segmentation(
        data, "resnet-focal", project=str(tmp_path), name="s", verbose=False, seed=5,
        **{k: v for k, v in kw.items() if k != "seed"}).last).model.named_parameters())  # fmt: skip
    assert any(not torch.equal(scratch[n], v) for n, v in start.items())
    with pytest.raises(ConfigError, match="resnet-focal .* cannot initialise a resnet-ce"):
        train_segmentation(data, "resnet-ce", weights=str(trained.best), project=str(tmp_path),
                           name="bad", verbose=False, **kw)  # fmt: skip
