"""The dataset writers' network image (data/output.py ``encode_training_image``): the encoding of
a frame with depth, the colour-only form for a frame without any depth reading, and the refusal
when the encoding has no colour-only form."""

import dataclasses

import numpy as np
import pytest

from pickpoint.data.output import encode_training_image
from pickpoint.errors import ConfigError
from pickpoint.rgbd import CameraRig, RGBDFrame
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.rgbd.encode import FAR_MM, NEAR_MM
from pickpoint.rgbd.encodings import get_encoding

RIG = CameraRig.from_intrinsics(Intrinsics(100.0, 100.0, 15.5, 11.5, 32, 24))
COLOR = np.random.default_rng(0).integers(0, 256, (24, 32, 3), dtype=np.uint8)


def test_a_frame_with_depth_gets_the_encoding():
    depth = np.full((24, 32), 600, np.uint16)
    enc = get_encoding("bgrd")
    x = encode_training_image(enc, COLOR, depth, RIG, "f0")
    ref = enc.encode(RGBDFrame(COLOR, depth, RIG, frame_id="f0"), NEAR_MM, FAR_MM)
    assert x.shape == (24, 32, 4) and np.array_equal(x, ref)


def test_a_frame_without_depth_gets_zero_depth_channels():
    x = encode_training_image(get_encoding("bgrd"), COLOR, np.zeros((24, 32), np.uint16), RIG, "f1")
    assert x.shape == (24, 32, 4) and not x[..., 3].any()
    np.testing.assert_array_equal(x[..., :3], COLOR[..., ::-1])


def test_an_encoding_without_a_colour_only_form_is_refused_with_the_frame():
    enc = dataclasses.replace(get_encoding("ctd"), encode_color_only=None)
    with pytest.raises(ConfigError, match="synth: frame f2 has no depth reading and encoding 'ctd' "
                       "cannot encode a frame without depth"):  # fmt: skip
        encode_training_image(enc, COLOR, np.zeros((24, 32), np.uint16), RIG, "f2")
