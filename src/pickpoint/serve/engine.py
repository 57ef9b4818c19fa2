"""One shared perception model, inference off the event loop, a bounded queue.

Seed 002 Fig. 3 runs perception on one device that the GUI and the cobot both talk to; here
one process holds one :class:`~pickpoint.pipeline.HarvestPerception` (loaded once, at start)
and every route and stream shares it. Inference runs in a single worker thread, so the event
loop keeps answering (health, settings, the WebSocket) while a frame is processed, and the
model never runs two frames at once. Requests beyond ``queue_bound`` (waiting plus running)
are refused at once with :class:`QueueFullError` (HTTP 503 with ``Retry-After``) instead of
piling up latency and memory.

Per-request settings (``settings`` form field) are applied in the worker thread, around the
one call, and restored after it (the method reads its options again both times,
:meth:`Method.reconfigure <pickpoint.pipeline.methods.Method.reconfigure>`); a different
``method`` uses (and caches) another perception built by the same factory.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

import numpy as np

from pickpoint.errors import PickpointError
from pickpoint.pipeline.config import PerceptionConfig

__all__ = ["Engine", "PerceptionFactory", "QueueFullError", "default_factory"]

log = logging.getLogger("pickpoint.serve")

#: ``factory(config) -> perception``: a :class:`~pickpoint.pipeline.HarvestPerception` or any
#: object with ``__call__(frame, frame_id=...) -> HarvestResult`` (tests inject fakes).
PerceptionFactory = Callable[[PerceptionConfig], Any]


class QueueFullError(PickpointError):
    """More requests are waiting for inference than the service queues (HTTP 503)."""

    status_code = 503


def default_factory(
    weights: str = "default",
    rig: Any = None,
    T_base_camera: np.ndarray | None = None,
    trust_checkpoint: bool = False,
) -> PerceptionFactory:
    """A factory building :class:`~pickpoint.pipeline.HarvestPerception` from ``weights``
    (``"default"``: the shipped model of the configured method)."""

    def build(config: PerceptionConfig) -> Any:
        from pickpoint.pipeline import HarvestPerception

        return HarvestPerception(
            weights, rig, T_base_camera, config=config, trust_checkpoint=trust_checkpoint
        )

    return build


def _reconfigure(method: Any, config: PerceptionConfig) -> None:
    """Give ``method`` the settings ``config``: :meth:`Method.reconfigure
    <pickpoint.pipeline.methods.Method.reconfigure>` (which also reads its options again),
    else (an object that is no pickpoint method, e.g. a test's fake) its ``config``."""
    reconfigure = getattr(method, "reconfigure", None)
    if callable(reconfigure):
        reconfigure(config)
    else:
        method.config = config


def _method_name(perception: Any) -> str | None:
    method = getattr(perception, "method", None)
    return getattr(method, "name", None) or (method if isinstance(method, str) else None)


class Engine:
    """The shared perception and its worker thread.

    Args:
        factory: builds a perception for a :class:`PerceptionConfig` (called in the worker).
        config: the initial settings.
        queue_bound: requests admitted at once (waiting + running).
    """

    def __init__(self, factory: PerceptionFactory, config: PerceptionConfig, queue_bound: int):
        self._factory = factory
        self.config = config
        self.queue_bound = queue_bound
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pickpoint-infer")
        self._perceptions: dict[str | None, Any] = {}
        self._pending = 0
        self._lock = threading.Lock()
        self.load_error: str | None = None

    # ---- model ---------------------------------------------------------------------------
    @property
    def model_loaded(self) -> bool:
        return bool(self._perceptions)

    @property
    def pending(self) -> int:
        """Requests admitted and not yet answered."""
        return self._pending

    def _get(self, config: PerceptionConfig) -> Any:
        """The perception for ``config.method`` (built on first use; worker thread only)."""
        key = config.method
        if key not in self._perceptions:
            for p in self._perceptions.values():  # "starbl" when the loaded model is StarBL
                if key is not None and _method_name(p) == key:
                    self._perceptions[key] = p
                    break
            else:
                log.info("loading perception (method %s)", key or "of the model")
                self._perceptions[key] = self._factory(config)
        return self._perceptions[key]

    def load(self) -> Any:
        """Build the perception of the current settings now (blocking); returns it."""
        return self._executor.submit(self._get, self.config).result()

    @property
    def perception(self) -> Any | None:
        """The perception of the current settings, or None before it is loaded."""
        return self._perceptions.get(self.config.method) or next(
            iter(self._perceptions.values()), None
        )

    def describe(self) -> dict[str, Any]:
        """``model`` (name), ``method`` and ``point_names`` of the loaded perception."""
        p = self.perception
        if p is None:
            return {"model": None, "method": None, "point_names": []}
        return {
            "model": getattr(p, "model_name", None),
            "method": _method_name(p),
            "point_names": list(getattr(p, "point_names", ())),
        }

    def method_of(self, config: PerceptionConfig) -> Any | None:
        """The method that runs ``config``: the loaded perception's method object when that
        perception is built, else the registered class of ``config.method``; ``None`` while
        the model's own method (``config.method`` null) is not loaded yet."""
        p = self._perceptions.get(config.method)
        if p is None and config.method is not None:
            p = next((q for q in list(self._perceptions.values())  # the worker may add one
                      if _method_name(q) == config.method), None)  # fmt: skip
        if p is not None:
            return getattr(p, "method", None)
        if config.method is None:
            return None
        from pickpoint.pipeline.methods import get_method

        return get_method(config.method)

    def operating_point(self) -> tuple[float, str] | None:
        """``(threshold, source)`` the loaded method applies under the current settings
        (:meth:`Method.operating_point <pickpoint.pipeline.methods.Method.operating_point>`);
        ``None`` before a model is loaded or for a method that cannot say."""
        p = self.perception
        answer = getattr(getattr(p, "method", None), "operating_point", None)
        return answer(self.config) if callable(answer) else None

    def set_config(self, config: PerceptionConfig) -> None:
        """Make ``config`` the settings of every later call (a new method loads on first use,
        in the worker thread: a ``PUT /v1/settings`` waits for it)."""
        self.config = config

    async def prepare_method(self, config: PerceptionConfig) -> None:
        """Build the perception of ``config`` in the worker (errors reach the caller)."""
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(self._executor, self._get, config)

    # ---- inference -----------------------------------------------------------------------
    @contextmanager
    def admitted(self):
        """Take a queue slot or raise :class:`QueueFullError` (no waiting)."""
        with self._lock:
            if self._pending >= self.queue_bound:
                raise QueueFullError(
                    f"the inference queue is full ({self._pending} request(s) waiting or "
                    f"running, bound {self.queue_bound}); retry shortly"
                )
            self._pending += 1
        try:
            yield
        finally:
            with self._lock:
                self._pending -= 1

    def _run(
        self,
        frame: Any,
        frame_id: str,
        config: PerceptionConfig,
        rig: Any,
        T_base_camera: np.ndarray | None,
    ) -> Any:
        p = self._get(config)
        saved = {}
        overrides = {"config": config}
        if rig is not None:
            overrides["rig"] = rig
        if T_base_camera is not None:
            overrides["T_base_camera"] = T_base_camera
        method = getattr(p, "method", None)
        method_saved = getattr(method, "config", None)
        if method_saved is not None:  # first: a refused option raises before anything changed
            _reconfigure(method, config)
        for name, value in overrides.items():
            saved[name] = getattr(p, name, None)
            setattr(p, name, value)
        try:
            return p(frame, frame_id=frame_id)
        finally:
            for name, value in saved.items():
                setattr(p, name, value)
            if method_saved is not None:
                _reconfigure(method, method_saved)

    async def perceive(
        self,
        frame: Any,
        frame_id: str,
        config: PerceptionConfig | None = None,
        rig: Any = None,
        T_base_camera: np.ndarray | None = None,
    ) -> Any:
        """Run the shared perception on ``frame`` in the worker thread.

        Raises:
            QueueFullError: ``queue_bound`` requests are already admitted.
        """
        with self.admitted():
            loop = asyncio.get_running_loop()
            return await loop.run_in_executor(
                self._executor,
                self._run, frame, frame_id, config or self.config, rig, T_base_camera,
            )  # fmt: skip

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)
