"""Training data is checked by pickpoint before Ultralytics starts (docs/trust.md)."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from pickpoint.cli import main
from pickpoint.errors import ConfigError, FileFormatError, ShapeError
from pickpoint.files import INCOMPLETE_MARKER
from pickpoint.models.datacheck import check_data_yaml, image_channels
from tests.models.conftest import make_dataset


@pytest.fixture
def ds(tmp_path) -> Path:
    return make_dataset(tmp_path / "ds", task="pose", channels=4, n_train=2, n_val=1, size=64)


def _edit(yaml_path: Path, **changes) -> Path:
    doc = yaml.safe_load(yaml_path.read_text())
    for k, v in changes.items():
        if v is None:
            doc.pop(k, None)
        else:
            doc[k] = v
    yaml_path.write_text(yaml.safe_dump(doc))
    return yaml_path


def test_a_good_dataset_passes_and_channels_are_read_from_headers(ds):
    doc = check_data_yaml(ds, channels=4, task="pose")
    assert doc["channels"] == 4
    img = next((ds.parent / "images" / "train").glob("*.png"))
    assert image_channels(img) == 4


def test_three_channel_pngs_in_a_four_channel_dataset_are_refused_with_the_file(ds):
    img = sorted((ds.parent / "images" / "val").glob("*.png"))[0]
    cv2.imwrite(str(img), np.zeros((64, 64, 3), np.uint8))
    with pytest.raises(ShapeError) as exc:
        check_data_yaml(ds, channels=4)
    assert str(img) in str(exc.value) and "3 channel(s)" in str(exc.value)
    assert "channels: 4" in str(exc.value)


def test_model_and_data_channel_mismatch(ds):
    with pytest.raises(ShapeError, match="model takes 3-channel input but the data declares"):
        check_data_yaml(ds, channels=3)


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"train": None}, "field 'train' missing"),
        ({"train": 5}, "field 'train' must be a path"),
        ({"names": "abc"}, "field 'names' must be a list"),
        ({"nc": 3}, "'names' has 2 entries but nc is 3"),
        ({"nc": "two"}, "field 'nc' must be a positive integer"),
        ({"channels": "four"}, "field 'channels' must be a positive integer"),
        ({"kpt_shape": [1, "x"]}, "kpt_shape"),
        ({"kpt_shape": None}, "kpt_shape"),
        ({"path": ["a"]}, "field 'path' must be a string"),
    ],
)
def test_malformed_fields_are_config_errors(ds, changes, match):
    _edit(ds, **changes)
    with pytest.raises(ConfigError, match=match) as exc:
        check_data_yaml(ds, task="pose")
    assert str(ds) in str(exc.value)


def test_missing_folder_is_refused_before_ultralytics_could_run_a_download_key(ds, tmp_path):
    marker = tmp_path / "DOWNLOAD_RAN"
    _edit(ds, val="images/nowhere", download=f"import pathlib; pathlib.Path('{marker}').touch()")
    with pytest.raises(FileFormatError, match="images/nowhere does not exist"):
        check_data_yaml(ds)
    assert main(["train", "--model", "starbl-yolo", "--data", str(ds), "--epochs", "1"]) == 2
    assert not marker.exists()


def test_not_yaml_not_mapping_no_images_no_labels(ds):
    bad = ds.parent / "bad.yaml"
    bad.write_text("train: [unclosed\n")
    with pytest.raises(FileFormatError, match="not valid YAML"):
        check_data_yaml(bad)
    bad.write_text("- a\n- b\n")
    with pytest.raises(ConfigError, match="must be a mapping, got list"):
        check_data_yaml(bad)
    for p in (ds.parent / "images" / "val").glob("*"):
        p.unlink()
    with pytest.raises(FileFormatError, match="split 'val' .* holds no images"):
        check_data_yaml(ds)
    shutil.rmtree(ds.parent / "labels" / "train")
    with pytest.raises(FileFormatError, match="no label files"):
        check_data_yaml(ds)


def test_interrupted_writer_output_is_refused(ds, capsys):
    (ds.parent / INCOMPLETE_MARKER).touch()
    with pytest.raises(FileFormatError, match="incomplete"):
        check_data_yaml(ds)
    assert main(["val", "--model", "starbl-yolo", "--data", str(ds)]) == 2
    err = capsys.readouterr().err
    assert "incomplete" in err and "Traceback" not in err


def test_cli_train_on_three_channel_images_is_one_line(ds, capsys):
    for img in (ds.parent / "images" / "train").glob("*.png"):
        cv2.imwrite(str(img), np.zeros((64, 64, 3), np.uint8))
    assert main(["train", "--model", "starbl-yolo", "--data", str(ds), "--epochs", "1"]) == 2
    err = capsys.readouterr().err
    assert "3 channel(s)" in err and err.count("\n") == 1


# ---- input encodings: a model is not trained on a dataset of another encoding -------------------


@pytest.fixture(scope="module")
def synth_ds(tmp_path_factory) -> dict[str, Path]:
    """Tiny ``pickpoint synth`` datasets in the bgrd and ctd encodings (data.yaml paths)."""
    from pickpoint.data.synth import SynthParams
    from pickpoint.data.writer import write_dataset

    root = tmp_path_factory.mktemp("enc")
    out = {}
    for name in ("bgrd", "ctd"):
        write_dataset(root / name, 4, seed=0, params=SynthParams(width=96, height=72),
                      ratios=(2, 1, 1), progress=False, encoding=name)  # fmt: skip
        out[name] = root / name / "data.yaml"
    return out


def test_a_dataset_of_another_encoding_is_refused_naming_both(synth_ds):
    path = synth_ds["bgrd"]
    with pytest.raises(ConfigError) as exc:
        check_data_yaml(path, channels=4, task="pose", encoding="ctd", model="yolov7-tiny-ctd")
    assert str(exc.value) == (
        f"{path}: the dataset is encoded 'bgrd' (B,G,R,D) but model yolov7-tiny-ctd takes 'ctd' "
        "(L,a,b,N); write it with pickpoint synth --encoding ctd"
    )
    with pytest.raises(ConfigError, match=r"encoded 'ctd' \(L,a,b,N\) but the model takes 'bgrd'"):
        check_data_yaml(synth_ds["ctd"], encoding="bgrd")
    assert check_data_yaml(synth_ds["ctd"], encoding="ctd")["encoding"] == "ctd"
    assert check_data_yaml(synth_ds["bgrd"], channels=4, encoding="bgrd")["encoding"] == "bgrd"


def test_channel_and_encoding_mismatch_names_both(synth_ds):
    with pytest.raises(ShapeError) as exc:
        check_data_yaml(synth_ds["bgrd"], channels=3, encoding="rgb", model="yolo-scm")
    msg = str(exc.value)
    assert "the model takes 3-channel input but the data declares channels: 4" in msg
    assert "encoded 'bgrd' (B,G,R,D) but model yolo-scm takes 'rgb' (B,G,R)" in msg


def test_a_dataset_without_encoding_is_accepted_when_channels_agree(ds):
    assert "encoding" not in yaml.safe_load(ds.read_text())
    for enc in ("bgrd", "ctd"):
        check_data_yaml(ds, channels=4, task="pose", encoding=enc)
    with pytest.raises(ShapeError, match="model takes 3-channel input"):
        check_data_yaml(ds, encoding="rgb")


def test_a_bgrd_dataset_read_as_three_channels_is_rgb(synth_ds, tmp_path):
    """``channels: 3`` makes Ultralytics read B, G, R only: how the RGB rows of seed 000 Table 1
    train on the RGB-D images (pickpoint.eval.dataset.absolute_data_yaml)."""
    from pickpoint.eval.dataset import absolute_data_yaml

    rgb = absolute_data_yaml(synth_ds["bgrd"], tmp_path / "data_3ch.yaml", channels=3)
    assert yaml.safe_load(rgb.read_text())["encoding"] == "bgrd"
    check_data_yaml(rgb, channels=3, task="pose", encoding="rgb")
    with pytest.raises(
        ConfigError,
        match=r"4 channels, but the data declares channels: 3 \(Ultralytics would read L,a,b\)",
    ):
        check_data_yaml(absolute_data_yaml(synth_ds["ctd"], tmp_path / "c3.yaml", channels=3))


def test_unknown_encoding_field_and_images_marked_otherwise(synth_ds, ds):
    _edit(ds, encoding="hsv")
    with pytest.raises(
        ConfigError,
        match="field 'encoding': unknown input encoding 'hsv'; known encodings: rgb, bgrd, ctd",
    ):
        check_data_yaml(ds)
    _edit(ds, encoding=None)
    # a ctd image among unmarked ones: refused against the model's encoding, naming the file
    ctd_png = next((synth_ds["ctd"].parent / "images" / "train").glob("*.png"))
    img = sorted((ds.parent / "images" / "val").glob("*.png"))[0]
    shutil.copy(ctd_png, img)
    with pytest.raises(
        ConfigError,
        match=rf"{img.name}: image is marked as encoding 'ctd' but the model's encoding is 'bgrd'",
    ):
        check_data_yaml(ds, encoding="bgrd")
    _edit(ds, encoding="bgrd")
    with pytest.raises(ConfigError, match="but the dataset's encoding is 'bgrd'"):
        check_data_yaml(ds)


def test_training_a_ctd_model_on_bgrd_data_is_refused_before_ultralytics(synth_ds, tmp_path):
    from pickpoint.models import create

    model = create("yolov7-tiny-ctd", scale="n")
    with pytest.raises(ConfigError, match="but model yolov7-tiny-ctd takes 'ctd' .*--encoding ctd"):
        model.train(data=str(synth_ds["bgrd"]), project=str(tmp_path), epochs=1, device="cpu")
    with pytest.raises(ConfigError, match="encoded 'ctd' .* but model starbl-yolo takes 'bgrd'"):
        create("starbl-yolo").val(data=str(synth_ds["ctd"]), device="cpu")
    assert not any(tmp_path.iterdir())  # nothing started


def test_cli_train_on_another_encoding_is_one_line(synth_ds, capsys):
    argv = ["train", "--model", "yolov7-tiny-ctd", "--data", str(synth_ds["bgrd"]), "--epochs", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "'bgrd' (B,G,R,D) but model yolov7-tiny-ctd takes 'ctd' (L,a,b,N)" in err
    assert err.count("\n") == 1
