"""Fails loudly when an Ultralytics release breaks what pickpoint's registry relies on.

pickpoint.models.registry wraps ``ultralytics.nn.tasks.parse_model`` and parses plug-in rows
through built-in stand-ins (C2f, Conv, nn.Identity, nn.Upsample). Each test names the assumption.
"""

from __future__ import annotations

import inspect

import pytest
import torch
import ultralytics
from ultralytics.nn import tasks
from ultralytics.nn.modules import C2f

import pickpoint.models
from pickpoint.errors import ConfigError
from pickpoint.models import registry
from pickpoint.models.modules import C2fStar, CoordAtt

TINY = {
    "nc": 2,
    "scales": {"n": [0.33, 0.25, 1024], "s": [0.33, 0.5, 1024]},
    "scale": "n",
    "backbone": [
        [-1, 1, "Conv", [64, 3, 2]],
        [-1, 1, "Conv", [128, 3, 2]],
        [-1, 6, "C2fStar", [128, True]],
        [-1, 1, "CoordAtt", []],
        [-1, 1, "Conv", [256, 3, 2]],
    ],
    "head": [
        [-1, 1, "CARAFE", [2]],
        [[-1, 3], 1, "Concat", [1]],
        [-1, 3, "C2f", [128]],
        [-1, 1, "Conv", [256, 3, 2]],
        [[7, 8], 1, "Detect", ["nc"]],
    ],
}


def test_ultralytics_version_is_the_pinned_one():
    assert ultralytics.__version__ == "8.4.190", "re-run this suite after changing the pin"


def test_parse_model_is_wrapped_once_and_signature_unchanged():
    pickpoint.models.ensure_registered()
    assert registry.is_installed(), "tasks.parse_model is not pickpoint's wrapper"
    hooked, original = tasks.parse_model, registry.original_parse_model()
    assert hooked is not original and hooked.__wrapped__ is original
    assert original.__module__ == "ultralytics.nn.tasks"
    params = list(inspect.signature(original).parameters)
    assert params == ["d", "ch", "verbose"], f"parse_model signature changed: {params}"
    registry.install()  # idempotent
    assert tasks.parse_model is hooked


def test_model_construction_still_goes_through_the_module_global_parse_model():
    src = inspect.getsource(tasks._initialize_yolo_model)
    assert "parse_model(deepcopy(model.yaml)" in src, "Ultralytics no longer builds via parse_model"


def test_stand_ins_are_still_scaled_like_builtins():
    # C2f is in parse_model's base and repeat sets (width-scaled, n inserted); Identity/Upsample
    # keep the input channels. These are the semantics the plug-in kinds borrow.
    src = inspect.getsource(registry.original_parse_model())
    for token in ("base_modules", "repeat_modules", "C2f,", "make_divisible", "c2 = ch[f]"):
        assert token in src, f"parse_model no longer contains {token!r}"
    m = tasks.DetectionModel(TINY, ch=4, verbose=False)
    layer = m.model[2]
    assert isinstance(layer, torch.nn.Sequential) and len(layer) == 2  # 6 * 0.33 -> 2 stacked
    assert all(isinstance(b, C2fStar) and len(b.m) == 1 for b in layer)
    assert layer[0].cv1.conv.in_channels == 32 and layer[0].cv2.conv.out_channels == 32
    assert isinstance(m.model[3], CoordAtt) and m.model[3].conv_h.out_channels == 32
    assert (m.model[2].i, m.model[2].f, m.model[2].type) == (2, -1, "pickpoint.C2fStar")
    assert m.model[2].np == sum(p.numel() for p in m.model[2].parameters())


def test_same_widths_as_the_builtin_row_it_stands_in_for():
    builtin = dict(TINY, backbone=[*TINY["backbone"][:2], [-1, 6, "C2f", [128, True]]], head=[])
    builtin["head"] = [[-1, 1, "Conv", [64, 1, 1]]]
    ours = dict(builtin, backbone=[*TINY["backbone"][:2], [-1, 6, "C2fStarInner", [128, True]]])
    for scale in ("n", "s"):
        a, _ = tasks.parse_model(dict(builtin, scale=scale), 3, verbose=False)
        b, _ = tasks.parse_model(dict(ours, scale=scale), 3, verbose=False)
        assert isinstance(a[2], C2f) and isinstance(b[2], C2fStar)
        assert len(a[2].m) == len(b[2].m)
        assert a[2].cv2.conv.out_channels == b[2].cv2.conv.out_channels


def test_forward_and_stride_of_a_stock_detection_model_with_plugins():
    m = tasks.DetectionModel(TINY, ch=4, verbose=False).eval()
    assert m.stride.tolist() == [4.0, 8.0]  # CARAFE doubles the stride-8 map back to 4
    y = m(torch.zeros(1, 4, 64, 64))
    assert y[0].shape[0] == 1


def test_plugin_names_do_not_shadow_ultralytics_layers():
    for name in registry.PLUGINS:
        assert name not in vars(tasks), f"Ultralytics now defines {name}; rename the plug-in"
    bad = registry.Plugin("Conv", "same", lambda *a: torch.nn.Identity(), (), "clash")
    with pytest.raises(ConfigError, match="already an Ultralytics layer"):
        registry.register_plugin(bad)


def test_restricted_loading_api_still_exists():
    pickpoint.models.ensure_registered()
    assert hasattr(tasks, "_SafeLoad") and hasattr(tasks._SafeLoad, "loading")
    assert hasattr(torch.serialization, "add_safe_globals")
    assert "safe_only" in inspect.signature(tasks.torch_safe_load).parameters
    safe = {
        f"{c.__module__}.{c.__qualname__}"
        for c in torch.serialization.get_safe_globals()
        if isinstance(c, type)
    }
    assert "pickpoint.models.modules.starblock.C2fStar" in safe
    assert "pickpoint.models.nets.PickpointPoseModel" in safe


def test_bad_plugin_rows_raise_config_errors():
    bad = dict(TINY, backbone=[[-1, 1, "Conv", [64, 3, 2]], [-1, 1, "C2fStar", ["wide"]]], head=[])
    with pytest.raises(ConfigError, match="output channels"):
        tasks.parse_model(bad, 3, verbose=False)
    bad = dict(
        TINY, backbone=[[-1, 1, "Conv", [64, 3, 2]], [-1, 1, "CoordAtt", [32, 7, 7]]], head=[]
    )
    with pytest.raises(ConfigError, match="at most"):
        tasks.parse_model(bad, 3, verbose=False)


_FRESH = r"""
import sys
import pickpoint.models.modules  # first import of Ultralytics happens inside this import
from ultralytics.nn import tasks
from pickpoint.models import registry
print(registry.is_installed(), getattr(tasks.parse_model, "_pickpoint_original", None) is not None)
rows = [[-1, 1, "Conv", [16, 3, 2]], [-1, 1, "CoordAtt", []]]
cfg = {"nc": 1, "backbone": rows, "head": [[-1, 1, "Conv", [16, 3, 2]]]}
m = tasks.DetectionModel(cfg, verbose=False)
print(type(m.model[1]).__name__, registry.is_installed())
"""


def test_import_order_cannot_break_registration():
    import subprocess
    import sys

    code = "import sys; import pickpoint.models; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "False", out.stderr  # importing pickpoint.models is cheap
    out = subprocess.run(
        [sys.executable, "-c", _FRESH], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr[-2000:]
    # mid-import: forwarding stub first, the real hook after the first model build
    assert out.stdout.split()[-4:] == ["False", "True", "CoordAtt", "True"], out.stdout


def test_every_ultralytics_checkpoint_read_goes_through_the_wrapped_loader():
    """pickpoint restricts loading by wrapping ``tasks.torch_safe_load`` (docs/trust.md). That
    covers ``YOLO(path)``, training resume, validation and ``AutoBackend`` only while they all
    reach it through ``load_checkpoint``, which must look the name up in ``tasks`` at call time."""
    from ultralytics.engine import model as engine_model
    from ultralytics.engine import trainer as engine_trainer
    from ultralytics.nn.backends import pytorch as backend_pytorch

    pickpoint.models.ensure_registered()
    assert getattr(tasks.torch_safe_load, "_pickpoint_restricted", False)
    assert "ckpt, weight = torch_safe_load(weight)" in inspect.getsource(tasks.load_checkpoint)
    for module in (engine_model, engine_trainer, backend_pytorch):
        src = inspect.getsource(module)
        assert "torch.load(" not in src, f"{module.__name__} now calls torch.load directly"
        assert "torch_safe_load" not in src.replace("load_checkpoint", ""), module.__name__
    # the same function object is what the library resolves from either import path
    import ultralytics.nn as unn

    assert unn.load_checkpoint is tasks.load_checkpoint
