"""Settings of the perception service (``pickpoint serve``; docs/serve.md).

Seed 001 ships its detector as a desktop tool (Fig. 14) and seed 002 runs the harvest loop from
a GUI linked to the Jetson and the cobot over TCP/IP (Fig. 3); :class:`ServeConfig` describes
the network side of that link for pickpoint: where it listens, who may talk to it, and how much
it accepts. The defaults are the safe ones: loopback only, no CORS, bounded uploads and queue.
"""

from __future__ import annotations

import ipaddress
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError
from pickpoint.pipeline.config import PerceptionConfig

__all__ = [
    "DEFAULT_STATE_DIR",
    "MODEL_THRESHOLD",
    "SETTING_KEYS",
    "TOKEN_ENV",
    "ServeConfig",
    "apply_settings",
    "is_loopback",
    "settings_view",
]

#: Environment variable holding the bearer token when ``--token`` is not given.
TOKEN_ENV = "PICKPOINT_TOKEN"
#: Where the service keeps its harvest log (``serve-harvest.db``) unless told otherwise.
DEFAULT_STATE_DIR = Path("runs") / "serve"


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (``127.0.0.0/8``, ``::1``)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass
class ServeConfig:
    """How the service listens and what it accepts.

    Attributes:
        host, port: bind address; ``127.0.0.1`` by default. Any other (non-loopback) host
            needs ``token``: the service refuses to start otherwise.
        token: bearer token required on every ``/v1`` route and the WebSocket
            (``Authorization: Bearer <token>``); ``None`` (loopback only) disables the check.
        max_upload_bytes: largest request body, bytes (``Content-Length`` and the bytes
            actually received are both checked); past it: HTTP 413.
        max_pixels: largest image (width x height, read from the PNG/JPEG/.npy header before
            decoding); past it: HTTP 413 naming the declared size (decompression bombs).
        queue_bound: requests waiting for or in inference at once; past it: HTTP 503 with
            ``Retry-After``.
        retry_after_s: the ``Retry-After`` value of that 503, seconds.
        cors_origins: origins allowed by CORS; empty (the default) sends no CORS headers.
        weights: model checkpoint path or ``"default"`` (the shipped model of the method).
        trust_checkpoint: load ``weights`` with full trust (docs/trust.md); off by default.
        perception: the initial :class:`~pickpoint.pipeline.PerceptionConfig` (changed at run
            time through ``PUT /v1/settings``).
        rig_path, hand_eye_path: camera rig / hand-eye files used when a request carries none.
        state_dir: folder of the service's harvest log (``serve-harvest.db``).
        frame_cache: recent frames kept in memory for ``/v1/frames/{id}/overlay.png``.
        stream_buffer: messages buffered per WebSocket client before it starts dropping.
        replay: a folder of frames replayed to ``/v1/stream`` at ``fps`` frames per second
            (looping when ``replay_loop``).
    """

    host: str = "127.0.0.1"
    port: int = 8000
    token: str | None = None
    max_upload_bytes: int = 32 * 1024 * 1024
    max_pixels: int = 25_000_000
    queue_bound: int = 8
    retry_after_s: int = 1
    cors_origins: tuple[str, ...] = ()
    weights: str = "default"
    trust_checkpoint: bool = False
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    rig_path: Path | None = None
    hand_eye_path: Path | None = None
    state_dir: Path = DEFAULT_STATE_DIR
    frame_cache: int = 32
    stream_buffer: int = 8
    replay: Path | None = None
    fps: float = 5.0
    replay_loop: bool = True

    def __post_init__(self) -> None:
        if self.token is not None and not str(self.token).strip():
            raise ConfigError("token must not be empty (omit it to disable authentication)")
        for name in ("max_upload_bytes", "max_pixels", "queue_bound", "frame_cache",
                     "stream_buffer", "retry_after_s"):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"ServeConfig.{name} must be a positive integer, got {value!r}")
        if (
            isinstance(self.port, bool)
            or not isinstance(self.port, int)
            or not 0 <= self.port <= 65535
        ):
            raise ConfigError(f"ServeConfig.port must be in 0..65535, got {self.port!r}")
        if not (isinstance(self.fps, int | float) and 0 < self.fps <= 1000):
            raise ConfigError(f"ServeConfig.fps must be in (0, 1000] frames/s, got {self.fps!r}")
        if not isinstance(self.perception, PerceptionConfig):
            raise ConfigError("ServeConfig.perception must be a PerceptionConfig")
        self.cors_origins = tuple(self.cors_origins)
        self.state_dir = Path(self.state_dir)

    def check_exposure(self) -> None:
        """Refuse a non-loopback ``host`` without a token (anyone on the network could drive
        the robot's perception otherwise)."""
        if not is_loopback(self.host) and not self.token:
            raise ConfigError(
                f"--host {self.host} exposes the service beyond this machine: give a bearer "
                f"token with --token TOKEN or the environment variable {TOKEN_ENV} (clients then "
                "send 'Authorization: Bearer TOKEN'), or bind 127.0.0.1"
            )

    @staticmethod
    def token_from_env() -> str | None:
        """``$PICKPOINT_TOKEN`` when set and not blank."""
        value = os.environ.get(TOKEN_ENV, "").strip()
        return value or None


#: The run-time settings of ``GET/PUT /v1/settings`` and the ``settings`` form field.
SETTING_KEYS = ("working_distance_m", "conf", "method", "ordering")
#: The ``conf`` value that removes the threshold override: back to the model's own threshold.
MODEL_THRESHOLD = "model"

#: ``method_of(config)``: the method that runs ``config`` (a loaded method object, or a method
#: class when not loaded yet), or ``None`` when unknown (:meth:`.engine.Engine.method_of`).
MethodLookup = Callable[[PerceptionConfig], Any]


def settings_view(
    config: PerceptionConfig,
    method: str | None = None,
    operating_point: tuple[float, str] | None = None,
) -> dict:
    """The settings document of ``config``: working distance in metres, ``conf`` and
    ``conf_source``, ``method`` (``method`` when the config names none: the loaded one),
    ``ordering``.

    ``conf`` is the final threshold of the loaded method, ``operating_point`` =
    ``Method.operating_point(config)`` (a score in [0, 1] and ``"model"``, ``"method_options"``
    or ``"conf"``); without one (no model loaded yet), ``PerceptionConfig.conf`` and a
    ``conf_source`` of ``None``.
    """
    conf, source = (config.conf, None) if operating_point is None else operating_point
    return {
        "working_distance_m": [config.near_mm / 1000.0, config.far_mm / 1000.0],
        "conf": conf,
        "conf_source": source,
        "method": config.method or method,
        "ordering": config.ordering,
    }


def apply_settings(
    config: PerceptionConfig, data: object, method_of: MethodLookup | None = None
) -> PerceptionConfig:
    """``config`` with the settings in ``data`` (a mapping of :data:`SETTING_KEYS`) applied,
    validated by :class:`PerceptionConfig` itself.

    ``conf`` is the final threshold of the method (docs/serve.md, "Settings"): a number sets
    ``PerceptionConfig.conf`` and, where the method has a ``threshold_option`` (starbl and ctd
    ``min_score``, tmppd and scm ``min_conf``), that entry of ``method_options``;
    :data:`MODEL_THRESHOLD` removes the entry (back to the model's calibrated threshold,
    ``PerceptionConfig.conf`` unchanged). A change of ``method`` drops the old method's
    threshold option (an override for one model does not carry to another) and writes a
    ``conf`` of the same change under the new method's name. ``method_of`` says which method
    runs a config; without it only ``PerceptionConfig.conf`` changes.

    Raises:
        ConfigError: unknown key, a working distance that is not ``[near, far]`` metres, an
            unknown method, or any value :class:`PerceptionConfig` or the method's options
            refuse; the message starts with the setting's name.
    """
    from pickpoint.pipeline.methods import method_names

    if not isinstance(data, dict):
        raise ConfigError(
            f"settings must be a JSON object with keys {', '.join(SETTING_KEYS)}, got "
            f"{type(data).__name__}"
        )
    unknown = sorted(str(k) for k in data if k not in SETTING_KEYS)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown setting; known: {', '.join(SETTING_KEYS)}")
    changes: dict = {}
    if "working_distance_m" in data:
        wd = data["working_distance_m"]
        ok = (
            isinstance(wd, list | tuple)
            and len(wd) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in wd)
        )
        if not ok:
            raise ConfigError(
                f"working_distance_m: expected [near, far] in metres (e.g. [0.3, 1.0]), got {wd!r}"
            )
        changes["near_mm"], changes["far_mm"] = wd[0] * 1000.0, wd[1] * 1000.0
    if "method" in data:
        name = data["method"]
        if name is not None and name not in method_names():
            raise ConfigError(
                f"method: unknown method {name!r}; choose one of {', '.join(method_names())}"
            )
        changes["method"] = name
    if "conf" in data:
        conf = data["conf"]
        if isinstance(conf, str) and conf != MODEL_THRESHOLD:
            raise ConfigError(
                f"conf: expected a number in [0, 1] or {MODEL_THRESHOLD!r} (the model's own "
                f"threshold), got {conf!r}"
            )
        if conf != MODEL_THRESHOLD:
            changes["conf"] = conf
    if "ordering" in data:
        changes["ordering"] = data["ordering"]
    try:
        new = replace(config, **changes)
    except ConfigError as exc:
        text = str(exc)
        if "near_mm" in text or "far_mm" in text:
            raise ConfigError(f"working_distance_m: {text} (millimetres)") from None
        key = next((k for k in ("conf", "ordering", "method") if k in text), "settings")
        raise ConfigError(f"{key}: {text}") from None
    if method_of is None:
        return new
    return _with_threshold(config, new, data, method_of)


def _with_threshold(
    config: PerceptionConfig, new: PerceptionConfig, data: dict, method_of: MethodLookup
) -> PerceptionConfig:
    """``new`` (``config`` with ``data`` applied) with the threshold override of
    :func:`apply_settings` in its ``method_options``, checked by the method that runs it."""
    before = method_of(config)
    after = method_of(new) if new.method != config.method else before
    # naming the loaded method (``starbl`` for the model's own StarBL) is no change of method
    names = {getattr(m, "name", None) for m in (before, after)}
    changed = after is not before and (len(names) > 1 or None in names)
    old_name = getattr(before, "threshold_option", None)
    name = getattr(after, "threshold_option", None)
    given = dict(new.method_options or {})
    opts = dict(given)
    if changed and old_name:
        opts.pop(old_name, None)
    if "conf" in data and name:
        if data["conf"] == MODEL_THRESHOLD:
            opts.pop(name, None)
        else:
            opts[name] = float(data["conf"])
    if opts != given:
        new = replace(new, method_options=opts or None)
    if after is None or not (changed or opts != given):
        return new
    from pickpoint.pipeline.methods import options_from_mapping

    try:
        if isinstance(after, type):  # not loaded yet: the options alone, as its constructor
            if getattr(after, "options_cls", None) is not None:
                options_from_mapping(after.options_cls, opts, after.name)
        elif callable(getattr(after, "operating_point", None)):
            after.operating_point(new)  # reads the options over the model's own
    except ConfigError as exc:
        raise ConfigError(f"{'conf' if 'conf' in data else 'method'}: {exc}") from None
    return new
