"""Fuzzing every calibration reader: a valid object or a PickpointError, never another exception.

Readers: ``CameraRig.from_dict`` (pickpoint and RealSense dumps), ``CameraRig.load`` (YAML/JSON
text), ``Intrinsics.from_dict`` (pickpoint, ROS CameraInfo, RealSense), ``load_hand_eye`` and
``check_rigid_transform``.
"""

import json
import math

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from pickpoint.errors import PickpointError
from pickpoint.rgbd import CameraRig, Intrinsics, check_rigid_transform, load_hand_eye

FUZZ = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

# ---- values a careless or hostile file may hold -------------------------------------------------
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.integers(10**300, 10**320),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["abc", "", "1e-3", "nan", "-inf", "0x10", "600", " 1 ", "1_000"]),
    st.text(max_size=8),
)
junk = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=4), inner, max_size=4)
    ),
    max_leaves=12,
)
good_number = st.floats(0.5, 2000.0)
size = st.integers(1, 4096)


def maybe(good):
    """Mostly plausible values, sometimes junk."""
    return st.one_of(good, good, junk)


def lists_of(element, n):
    return st.one_of(st.lists(element, min_size=n, max_size=n), st.lists(element, max_size=n + 2))


def quaternion_transform(q, t):
    w, x, y, z = q / np.linalg.norm(q)
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = t
    return T


quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).map(np.array)
translations = st.lists(st.floats(-2.8, 2.8), min_size=3, max_size=3)
rigid = st.builds(
    quaternion_transform, quaternions.filter(lambda q: np.linalg.norm(q) > 0.1), translations
)
matrix_like = st.one_of(
    rigid.map(lambda T: T.tolist()),
    lists_of(lists_of(maybe(st.floats(-2, 2)), 4), 4),
    junk,
)

pickpoint_intrinsics = st.fixed_dictionaries(
    {},
    optional={
        "fx": maybe(good_number), "fy": maybe(good_number), "cx": maybe(good_number),
        "cy": maybe(good_number), "width": maybe(size), "height": maybe(size),
        "distortion": maybe(st.lists(st.floats(-1, 1), max_size=8)),
    },
)  # fmt: skip
ros_camera_info = st.fixed_dictionaries(
    {},
    optional={
        "K": maybe(st.builds(lambda f, c: [f, 0, c, 0, f, c, 0, 0, 1], good_number, good_number)),
        "k": lists_of(maybe(good_number), 9), "width": maybe(size), "height": maybe(size),
        "D": maybe(st.lists(st.floats(-1, 1), max_size=5)), "d": junk,
    },
)  # fmt: skip
realsense_intrinsics = st.fixed_dictionaries(
    {"ppx": maybe(good_number)},
    optional={
        "fx": maybe(good_number), "fy": maybe(good_number), "ppy": maybe(good_number),
        "width": maybe(size), "height": maybe(size), "model": st.text(max_size=6),
        "coeffs": maybe(st.lists(st.floats(), max_size=5)),
    },
)  # fmt: skip
any_intrinsics = st.one_of(pickpoint_intrinsics, ros_camera_info, realsense_intrinsics, junk)
realsense_extrinsics = st.one_of(
    st.fixed_dictionaries(
        {},
        optional={
            "rotation": st.one_of(
                rigid.map(lambda T: T[:3, :3].T.ravel().tolist()),
                lists_of(maybe(st.floats(-1, 1)), 9),
                junk,
            ),
            "translation": st.one_of(translations, lists_of(maybe(st.floats()), 3), junk),
        },
    ),
    junk,
)  # fmt: skip
rig_dicts = st.one_of(
    st.fixed_dictionaries(
        {"color": any_intrinsics},
        optional={
            "depth": st.one_of(st.none(), any_intrinsics), "T_color_depth": matrix_like,
            "depth_to_color": realsense_extrinsics, "depth_scale": maybe(st.floats(1e-5, 0.01)),
            "T_colour_depth": matrix_like,
        },
    ),
    any_intrinsics,
)  # fmt: skip


def paths_of(data, prefix=()):
    """Every key path into nested dicts."""
    out = []
    for k, v in data.items():
        out.append((*prefix, k))
        if isinstance(v, dict):
            out.extend(paths_of(v, (*prefix, k)))
    return out


@st.composite
def mutated(draw, valid):
    """A valid structure, with one field replaced by junk or deleted (one time in three)."""
    data = draw(valid)
    if not isinstance(data, dict) or draw(st.integers(0, 2)) > 0:
        return data
    path = draw(st.sampled_from(paths_of(data)))
    node = data
    for k in path[:-1]:
        node = node[k]
    if draw(st.booleans()):
        del node[path[-1]]
    else:
        node[path[-1]] = draw(junk)
    return data


valid_intrinsics = st.fixed_dictionaries(
    {"fx": good_number, "fy": good_number, "cx": good_number, "cy": good_number,
     "width": size, "height": size},
    optional={"distortion": st.lists(st.floats(-1, 1), max_size=5)},
)  # fmt: skip
valid_ros = st.fixed_dictionaries(
    {"K": st.builds(lambda f, c: [f, 0, c, 0, f, c, 0, 0, 1], good_number, good_number),
     "width": size, "height": size, "D": st.lists(st.floats(-1, 1), max_size=5)},
)  # fmt: skip
valid_rs_extrinsics = st.fixed_dictionaries(
    {"rotation": rigid.map(lambda T: T[:3, :3].T.ravel().tolist()), "translation": translations}
)
valid_rigs = st.fixed_dictionaries(
    {"color": valid_intrinsics},
    optional={
        "depth": st.one_of(st.none(), valid_intrinsics),
        "depth_scale": st.floats(1e-5, 0.01),
    },
).flatmap(
    lambda d: st.one_of(
        st.just(d),
        rigid.map(lambda T: {**d, "T_color_depth": T.tolist()}),
        valid_rs_extrinsics.map(lambda e: {**d, "depth_to_color": e}),
    )
)


def check_valid_rig(rig: CameraRig) -> None:
    for intr in (rig.color, rig.depth_intrinsics):
        assert all(math.isfinite(v) for v in (intr.fx, intr.fy, intr.cx, intr.cy))
        assert intr.fx > 0 and intr.fy > 0 and intr.width >= 1 and intr.height >= 1
        assert isinstance(intr.width, int) and all(math.isfinite(d) for d in intr.distortion)
    T = rig.T_color_depth
    assert T.shape == (4, 4) and np.all(np.isfinite(T))
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-4)
    assert math.isfinite(rig.depth_scale) and rig.depth_scale > 0


def parse_or_refuse(fn, *args):
    """Run a reader: return its result, or None when it refused with a PickpointError."""
    try:
        out = fn(*args)
    except PickpointError as exc:
        assert str(exc) and "\n" not in str(exc).strip()
        event(f"refused: {type(exc).__name__}")
        return None
    event("parsed")
    return out


# ---- properties ---------------------------------------------------------------------------------
@FUZZ
@given(st.one_of(mutated(valid_rigs), mutated(valid_rigs), rig_dicts))
def test_rig_dicts(data):
    rig = parse_or_refuse(CameraRig.from_dict, data)
    if rig is not None:
        check_valid_rig(rig)
        assert CameraRig.from_dict(rig.to_dict()) == rig


@FUZZ
@given(st.one_of(mutated(valid_intrinsics), mutated(valid_ros), any_intrinsics))
def test_intrinsics_dicts(data):
    intr = parse_or_refuse(Intrinsics.from_dict, data)
    if intr is not None:
        assert Intrinsics.from_dict(intr.to_dict()) == intr


@FUZZ
@given(st.one_of(mutated(valid_ros), ros_camera_info))
def test_ros_camera_info(msg):
    intr = parse_or_refuse(Intrinsics.from_ros_camera_info, msg)
    if intr is not None:
        assert intr.fx > 0 and intr.width >= 1


valid_realsense_intrinsics = st.fixed_dictionaries(
    {"fx": good_number, "fy": good_number, "ppx": good_number, "ppy": good_number,
     "width": size, "height": size, "coeffs": st.lists(st.floats(-1, 1), max_size=5)},
)  # fmt: skip


@FUZZ
@given(
    st.one_of(valid_realsense_intrinsics, valid_realsense_intrinsics, realsense_intrinsics),
    st.one_of(mutated(valid_rs_extrinsics), mutated(valid_rs_extrinsics), realsense_extrinsics),
    maybe(st.floats(1e-5, 0.01)),
)
def test_realsense_dumps(intr, extr, scale):
    dump = {"color": intr, "depth": intr, "depth_to_color": extr, "depth_scale": scale}
    rig = parse_or_refuse(CameraRig.from_dict, dump)
    if rig is not None:
        check_valid_rig(rig)


def _dump(data, fmt):
    if fmt == "json":
        return json.dumps(data)
    return yaml.safe_dump(data)


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@FUZZ
@given(
    st.one_of(
        st.tuples(st.one_of(mutated(valid_rigs), rig_dicts), st.sampled_from(["json", "yaml"])).map(
            lambda t: (_dump(*t), t[1])
        ),
        st.tuples(mutated(valid_rigs), st.sampled_from(["json", "yaml"])).map(
            lambda t: (_dump(*t), t[1])
        ),
        st.tuples(st.text(max_size=60), st.sampled_from(["json", "yaml"])),
        st.tuples(
            st.sampled_from(
                ["color: [", "color: {fx: &a [*a]}", "{", "!!python/object:os.system", "\t-"]
            ),
            st.sampled_from(["json", "yaml"]),
        ),
    ),
    st.binary(max_size=4),
)
def test_rig_files(fuzz_dir, text_fmt, tail):
    text, fmt = text_fmt
    path = fuzz_dir / f"rig.{fmt}"
    path.write_bytes(text.encode("utf-8", "surrogatepass") + tail)
    rig = parse_or_refuse(CameraRig.load, path)
    if rig is not None:
        check_valid_rig(rig)


@FUZZ
@given(
    st.one_of(matrix_like, st.dictionaries(st.sampled_from(["T_base_camera", "T"]), matrix_like)),
    st.sampled_from(["json", "yaml"]),
)
def test_hand_eye_files(fuzz_dir, data, fmt):
    path = fuzz_dir / f"hand_eye.{fmt}"
    try:
        path.write_text(_dump(data, fmt))
    except (ValueError, TypeError, yaml.YAMLError):
        assume(False)  # not representable in the format (e.g. a huge int in YAML)
    T = parse_or_refuse(load_hand_eye, path)
    if T is not None:
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-4)


@FUZZ
@given(
    st.one_of(
        matrix_like, st.lists(st.lists(st.floats(), min_size=4, max_size=4), min_size=4, max_size=4)
    )
)
def test_check_rigid_transform_never_crashes(value):
    T = parse_or_refuse(check_rigid_transform, value)
    if T is not None:
        assert T.shape == (4, 4) and np.all(np.isfinite(T)) and np.linalg.det(T[:3, :3]) > 0.99


@FUZZ
@given(rigid)
def test_rotations_from_random_quaternions_are_accepted(T):
    np.testing.assert_array_equal(check_rigid_transform(T), T)
    np.testing.assert_array_equal(check_rigid_transform(T.tolist()), T)


@FUZZ
@given(
    rigid,
    st.sampled_from(["scale", "mirror", "nan", "inf", "mm", "last_row"]),
    st.floats(1.01, 10) | st.floats(0.01, 0.99),
    st.integers(0, 2),
)
def test_defective_transforms_are_refused(T, defect, factor, axis):
    T = T.copy()
    if defect == "scale":
        T[:3, axis] *= factor
    elif defect == "mirror":
        T[:3, axis] *= -1
    elif defect == "nan":
        T[axis, 3] = np.nan
    elif defect == "inf":
        T[axis, axis] = np.inf
    elif defect == "mm":
        T[:3, 3] = 0.0
        T[axis, 3] = 5.001 + 1000 * factor
    else:
        T[3, axis] = factor
    with pytest.raises(PickpointError):
        check_rigid_transform(T)
