"""The one place where pickpoint hooks into Ultralytics: plug-in layers for ordinary model YAMLs.

Ultralytics resolves a YAML row ``[from, n, Name, args]`` in ``ultralytics.nn.tasks.parse_model``
by looking ``Name`` up in that module's globals, and only a fixed set of built-in classes gets the
width/depth scaling (input channels inferred, output channels ``make_divisible(c2 * width, 8)``,
repeats ``round(n * depth)``). Research forks edit ``tasks.py`` to add their layers. pickpoint does
not; instead:

1. each plug-in declares a built-in *stand-in* with the same channel semantics: ``C2fStar`` parses
   like ``C2f`` (width- and depth-scaled), ``CoordAtt``/``CBAM``/``SimAM`` like ``nn.Identity``
   (channel-preserving), ``CARAFE`` like ``nn.Upsample``, ``DWSConv`` like ``Conv``;
2. the hooked ``parse_model`` rewrites the rows to stand-ins and calls Ultralytics' own parser;
3. it reads the resolved input/output channels (one no-grad pass of a 64x64 zero image through
   the stand-in layers up to the last plug-in) and repeats (from the stand-in, e.g. ``len(C2f.m)``);
4. it builds the plug-ins with those numbers and swaps them in place, keeping Ultralytics' layer
   attributes ``i``, ``f``, ``type``, ``np``.

The hook is a wrapper around ``ultralytics.nn.tasks.parse_model`` set by :func:`install`, which
also registers every pickpoint class with ``torch.serialization.add_safe_globals`` and wraps
``ultralytics.nn.tasks.torch_safe_load`` so that every checkpoint loads under Ultralytics'
restricted (``weights_only``) loading by default (:mod:`pickpoint.models.checkpoints`,
docs/trust.md). No Ultralytics file is edited and the original parser always builds the model.

When it runs: importing :mod:`pickpoint.models` calls :func:`activate`, which installs at once if
Ultralytics is loaded, else the moment ``ultralytics.nn.tasks`` finishes importing (a one-shot
import hook). If that moment falls inside the import of a pickpoint.models module (so pickpoint's
classes are half-defined), two tiny forwarding stubs stand in for ``parse_model`` and
``torch_safe_load`` and complete :func:`install` on their first call. This module imports only the
standard library at import time, so ``pickpoint --help`` stays fast.
``tests/models/test_ultralytics_hook.py`` fails loudly when a new Ultralytics release changes
anything this relies on.
"""

from __future__ import annotations

import copy
import functools
import importlib.abc
import importlib.util
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from pickpoint.errors import ConfigError

if TYPE_CHECKING:
    from torch import nn

__all__ = [
    "PLUGINS",
    "Plugin",
    "activate",
    "install",
    "is_installed",
    "original_parse_model",
    "register_plugin",
    "safe_classes",
]

_TASKS = "ultralytics.nn.tasks"

#: How a plug-in's row is parsed by Ultralytics before the real module replaces the stand-in.
#: ``same``: channel-preserving (stand-in ``nn.Identity``; ``n > 1`` stacks n copies).
#: ``upsample``: channel-preserving, spatial x ``args[0]`` (stand-in ``nn.Upsample``).
#: ``width``: ``args[0]`` is the output width, scaled like ``Conv`` (stand-in ``Conv(args[:3])``).
#: ``width_repeat``: ``args[0]`` is the output width, ``n`` depth-scaled like ``C2f``.
Kind = Literal["same", "upsample", "width", "width_repeat"]

_STAND_IN: dict[str, str] = {
    "same": "nn.Identity",
    "upsample": "nn.Upsample",
    "width": "Conv",
    "width_repeat": "C2f",
}

#: Side of the zero image used to trace resolved channels through the stand-in layers.
_TRACE_SIZE = 64


@dataclass(frozen=True)
class Plugin:
    """A layer that model YAMLs can name.

    Attributes:
        name: the name used in the YAML's module column.
        kind: how the row is parsed (see :data:`Kind`).
        build: ``build(c1, c2, n, args) -> nn.Module`` with the resolved input channels ``c1``,
            output channels ``c2``, repeats ``n`` and the row's own arguments (after ``c2`` for the
            ``width`` kinds).
        classes: every class the built module may contain (registered as safe globals).
        summary: one line for docs and error messages.
    """

    name: str
    kind: Kind
    build: Callable[[int, int, int, list[Any]], nn.Module]
    classes: tuple[type, ...]
    summary: str


PLUGINS: dict[str, Plugin] = {}


def _tasks():
    return importlib.import_module(_TASKS)


def register_plugin(plugin: Plugin) -> Plugin:
    """Add ``plugin`` to :data:`PLUGINS`; its name must not shadow an Ultralytics layer."""
    if plugin.kind not in _STAND_IN:
        raise ConfigError(
            f"plug-in {plugin.name!r}: unknown kind {plugin.kind!r}, expected {sorted(_STAND_IN)}"
        )
    if plugin.name in vars(_tasks()) and plugin.name not in PLUGINS:
        raise ConfigError(
            f"plug-in name {plugin.name!r} is already an Ultralytics layer "
            "(ultralytics.nn.tasks); choose another name"
        )
    PLUGINS[plugin.name] = plugin
    if is_installed():
        import torch

        torch.serialization.add_safe_globals(list(plugin.classes))
    return plugin


def _stack(make: Callable[[int], nn.Module], c1: int, c2: int, n: int) -> nn.Module:
    """``n`` modules in a row: the first ``c1 -> c2``, the rest ``c2 -> c2`` (as Ultralytics)."""
    from torch import nn

    if n <= 1:
        return make(c1)
    return nn.Sequential(make(c1), *(make(c2) for _ in range(n - 1)))


def _args(args: Sequence[Any], name: str, most: int) -> list[Any]:
    if len(args) > most:
        raise ConfigError(f"{name} takes at most {most} YAML arguments, got {list(args)}")
    return list(args)


def _builtin_plugins() -> tuple[Plugin, ...]:
    """pickpoint's own plug-ins (imports the layer classes)."""
    from pickpoint.models import modules as pm

    def c2fstar_stacked(c1: int, c2: int, n: int, args: list[Any]) -> nn.Module:
        """Seed 000 Table 1 counts: n stacked C2f-Star modules with one StarBlock each."""
        shortcut, *rest = _args(args, "C2fStar", 3) or [True]
        return _stack(lambda ci: pm.C2fStar(ci, c2, 1, bool(shortcut), *rest), c1, c2, n)

    def c2fstar_inner(c1: int, c2: int, n: int, args: list[Any]) -> nn.Module:
        shortcut, *rest = _args(args, "C2fStarInner", 3) or [True]
        return pm.C2fStar(c1, c2, n, bool(shortcut), *rest)

    def same(factory: Callable[..., nn.Module], name: str, most: int):
        def build(c1: int, c2: int, n: int, args: list[Any]) -> nn.Module:
            a = _args(args, name, most)
            return _stack(lambda ci: factory(ci, *a), c1, c2, n)

        return build

    def carafe(c1: int, c2: int, n: int, args: list[Any]) -> nn.Module:
        if n != 1:
            raise ConfigError(f"CARAFE rows take n = 1, got {n}")
        return pm.CARAFE(c1, *_args(args, "CARAFE", 4))

    def cmunext(c1: int, c2: int, n: int, args: list[Any]) -> nn.Module:
        return pm.CMUNeXt(c1, c2, n, *_args(args, "CMUNeXt", 2))

    def dwsconv(c1: int, c2: int, n: int, args: list[Any]) -> nn.Module:
        if n != 1:
            raise ConfigError(f"DWSConv rows take n = 1, got {n}")
        return pm.DWSConv(c1, c2, *_args(args, "DWSConv", 2))

    def coordatt(c1: int, *a: Any) -> nn.Module:
        return pm.CoordAtt(c1, None, *a)

    star = (pm.C2fStar, pm.StarBlock, pm.ConvBN)
    return (
        Plugin("C2fStar", "width_repeat", c2fstar_stacked, star, "C2f-Star, n stacked (seed 000)"),
        Plugin("C2fStarInner", "width_repeat", c2fstar_inner, star, "one C2f, n StarBlocks"),
        Plugin("StarBlock", "same", same(pm.StarBlock, "StarBlock", 2), star[1:], "seed 000"),
        Plugin("CoordAtt", "same", same(coordatt, "CoordAtt", 1), (pm.CoordAtt,), "seed 000"),
        Plugin("CBAM", "same", same(pm.CBAM, "CBAM", 2), (pm.CBAM,), "seed 001 §2.5.3"),
        Plugin("CARAFE", "upsample", carafe, (pm.CARAFE,), "seed 001 §2.5.2"),
        Plugin("SimAM", "same", same(pm.SimAM, "SimAM", 1), (pm.SimAM,), "seed 003"),
        Plugin("CMUNeXt", "width_repeat", cmunext, (pm.CMUNeXt, pm.CMUNeXtStage), "seed 003"),
        Plugin("DWSConv", "width", dwsconv, (pm.DWSConv,), "seed 001 §2.5.1"),
    )


def _stand_in_args(kind: Kind, args: list[Any], name: str) -> list[Any]:
    if kind == "same":
        return []
    if kind == "upsample":
        scale = args[0] if args else 2
        if not isinstance(scale, int) or scale < 1:
            raise ConfigError(
                f"{name}: first argument is the integer up-sampling scale, got {scale!r}"
            )
        return [None, scale, "nearest"]
    if not args or not isinstance(args[0], int):
        raise ConfigError(f"{name}: first argument must be the output channels (int), got {args!r}")
    return list(args[:3]) if kind == "width" else [args[0]]


def _repeats(kind: Kind, stand_in: nn.Module) -> int:
    """Depth-scaled repeats as Ultralytics resolved them on the stand-in."""
    from torch import nn

    if kind == "width_repeat":
        return len(stand_in.m)  # C2f keeps its n Bottlenecks in .m
    return len(stand_in) if isinstance(stand_in, nn.Sequential) else 1


def _trace_channels(model: nn.Sequential, ch: int, upto: int) -> dict[int, tuple[int, int]]:
    """Input and output channels of layers ``0..upto`` from one no-grad pass of a zero image."""
    import torch

    x: Any = torch.zeros(1, ch, _TRACE_SIZE, _TRACE_SIZE)
    outputs: list[Any] = []
    io: dict[int, tuple[int, int]] = {}
    training = model.training
    model.eval()
    try:
        with torch.no_grad():
            for m in model[: upto + 1]:
                if m.f != -1:  # same routing as BaseModel._predict_once
                    f = m.f
                    x = (
                        outputs[f]
                        if isinstance(f, int)
                        else [x if j == -1 else outputs[j] for j in f]
                    )
                c_in = x.shape[1] if torch.is_tensor(x) else -1
                x = m(x)
                io[m.i] = (c_in, x.shape[1])
                outputs.append(x)
    finally:
        model.train(training)
    return io


def _make_parse_model(original: Callable[..., Any]) -> Callable[..., Any]:
    """Ultralytics' ``parse_model`` with pickpoint plug-ins resolved through their stand-ins."""
    from ultralytics.utils import LOGGER

    @functools.wraps(original)
    def parse_model(d: dict, ch: int, verbose: bool = True):
        d = copy.deepcopy(d)
        rows = d.get("backbone", []) + d.get("head", [])
        found: dict[int, tuple[Plugin, list[Any]]] = {}
        for i, row in enumerate(rows):
            name = row[2] if len(row) == 4 else None
            if isinstance(name, str) and name in PLUGINS:
                plugin = PLUGINS[name]
                args = list(row[3])
                row[2], row[3] = _STAND_IN[plugin.kind], _stand_in_args(plugin.kind, args, name)
                found[i] = (plugin, args)
        model, save = original(d, ch, verbose)
        if not found:
            return model, save
        io = _trace_channels(model, ch if isinstance(ch, int) else ch[0], max(found))
        for i, (plugin, args) in found.items():
            stand_in = model[i]
            c1, c2 = io[i]
            n = _repeats(plugin.kind, stand_in)
            extra = args[1:] if plugin.kind in ("width", "width_repeat") else args
            new = plugin.build(c1, c2, n, list(extra))
            new.i, new.f = stand_in.i, stand_in.f
            new.type = f"pickpoint.{plugin.name}"
            new.np = sum(p.numel() for p in new.parameters())
            model[i] = new
            if verbose:
                LOGGER.info(
                    f"pickpoint: layer {i} {_STAND_IN[plugin.kind]} -> {plugin.name}"
                    f"(c1={c1}, c2={c2}, n={n}, args={extra}) {new.np:,} params"
                )
        return model, save

    parse_model._pickpoint_hook = True  # type: ignore[attr-defined]
    parse_model._pickpoint_original = original  # type: ignore[attr-defined]
    return parse_model


def original_parse_model() -> Callable[..., Any]:
    """Ultralytics' own ``parse_model`` (what the hook delegates to)."""
    current = _tasks().parse_model
    return getattr(current, "_pickpoint_original", current)


def is_installed() -> bool:
    """Whether ``ultralytics.nn.tasks.parse_model`` is pickpoint's wrapper (not a stub)."""
    tasks = sys.modules.get(_TASKS)
    return bool(tasks is not None and getattr(tasks.parse_model, "_pickpoint_hook", False))


def safe_classes() -> list[type]:
    """Every pickpoint class that can appear in a checkpoint (for ``add_safe_globals``)."""
    from pickpoint.models import nets  # model classes with pickpoint's loss selection

    classes: list[type] = []
    for plugin in PLUGINS.values():
        classes.extend(c for c in plugin.classes if c not in classes)
    classes.extend(c for c in nets.MODEL_CLASSES if c not in classes)
    return classes


def install() -> None:
    """Install the parse hook and register safe globals now; idempotent (imports Ultralytics)."""
    import torch

    tasks = _tasks()
    for plugin in _builtin_plugins():
        if plugin.name not in PLUGINS:
            register_plugin(plugin)
    current = tasks.parse_model
    if not getattr(current, "_pickpoint_hook", False):
        tasks.parse_model = _make_parse_model(getattr(current, "_pickpoint_original", current))
    load = tasks.torch_safe_load
    load = getattr(load, "_pickpoint_stub_for", None) or load
    if not getattr(load, "_pickpoint_restricted", False):
        from pickpoint.models.checkpoints import make_restricted_loader

        load = make_restricted_loader(load)
    tasks.torch_safe_load = load
    torch.serialization.add_safe_globals(safe_classes())


def _busy() -> bool:
    """Whether a pickpoint.models module (other than this one) is mid-import."""
    for name, module in list(sys.modules.items()):
        if name.startswith("pickpoint.models.") and name != __name__:
            if getattr(getattr(module, "__spec__", None), "_initializing", False):
                return True
    return False


def _install_stubs(tasks: Any) -> None:
    """Forwarding stubs that finish :func:`install` on first use (see module docstring)."""
    parse, load = tasks.parse_model, tasks.torch_safe_load

    @functools.wraps(parse)
    def parse_model(*args: Any, **kwargs: Any):
        install()
        return tasks.parse_model(*args, **kwargs)

    @functools.wraps(load)
    def torch_safe_load(*args: Any, **kwargs: Any):
        install()
        return tasks.torch_safe_load(*args, **kwargs)

    parse_model._pickpoint_original = parse  # type: ignore[attr-defined]
    torch_safe_load._pickpoint_stub_for = load  # type: ignore[attr-defined]
    tasks.parse_model, tasks.torch_safe_load = parse_model, torch_safe_load


def _on_tasks_loaded() -> None:
    tasks = sys.modules[_TASKS]
    if _busy():
        _install_stubs(tasks)
    else:
        install()


class _WhenUltralyticsLoads(importlib.abc.MetaPathFinder):
    """One-shot import hook: runs :func:`_on_tasks_loaded` right after ``ultralytics.nn.tasks``."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None):
        if fullname != _TASKS:
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)  # one-shot; also keeps find_spec below from recursing
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_hook(module: Any) -> None:
            exec_module(module)
            _on_tasks_loaded()

        spec.loader.exec_module = exec_and_hook  # type: ignore[method-assign]
        return spec


def activate() -> None:
    """Install now if Ultralytics is loaded, else once it is (``import pickpoint.models``)."""
    if _TASKS in sys.modules:
        _on_tasks_loaded()
    elif not any(isinstance(f, _WhenUltralyticsLoads) for f in sys.meta_path):
        sys.meta_path.insert(0, _WhenUltralyticsLoads())
