"""The FastAPI application of ``pickpoint serve`` (routes: docs/serve.md).

:func:`create_app` wires the shared :class:`~pickpoint.serve.engine.Engine`, the result hub of
``/v1/stream``, the session log and the recent-frame cache into one app. Every error leaves as
JSON ``{"error": {"type": <exception class>, "message": <text>}}`` with a 4xx/5xx code; an
unexpected exception is logged with its traceback on the server and answered 500 without it.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import re
import secrets
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, FastAPI, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from pickpoint.errors import ConfigError, PickpointError
from pickpoint.pipeline.config import PerceptionConfig
from pickpoint.serve import uploads
from pickpoint.serve.config import ServeConfig, apply_settings, settings_view
from pickpoint.serve.engine import Engine, PerceptionFactory, QueueFullError, default_factory
from pickpoint.serve.session import Sessions
from pickpoint.serve.stream import Hub, pump, replay_folder

__all__ = ["FRAME_ID_PATTERN", "AuthError", "create_app"]

log = logging.getLogger("pickpoint.serve")

STATIC_DIR = Path(__file__).parent / "static"
#: Frame ids the service hands out (and the only ones the overlay route looks up).
FRAME_ID_PATTERN = re.compile(r"[0-9a-f]{16}")


class AuthError(PickpointError):
    """Missing or wrong bearer token (HTTP 401)."""

    status_code = 401


class NotFoundError(PickpointError):
    """No such frame (HTTP 404)."""

    status_code = 404


def _error(exc_type: str, message: str, status: int, headers: dict | None = None) -> JSONResponse:
    body = {"error": {"type": exc_type, "message": message}}
    return JSONResponse(body, status_code=status, headers=headers)


def _status(exc: PickpointError) -> int:
    return int(getattr(exc, "status_code", 422))


class FrameCache:
    """Bounded LRU of recent frames: id -> (colour RGB, result), for the overlay route."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[str, tuple[Any, Any]] = OrderedDict()
        self._lock = threading.Lock()

    def put(self, frame_id: str, color: Any, result: Any) -> None:
        with self._lock:
            self._items[frame_id] = (color, result)
            self._items.move_to_end(frame_id)
            while len(self._items) > self.size:
                self._items.popitem(last=False)

    def get(self, frame_id: str) -> tuple[Any, Any] | None:
        with self._lock:
            item = self._items.get(frame_id)
            if item is not None:
                self._items.move_to_end(frame_id)
            return item


def _token_ok(expected: str | None, header: str | None, query: str | None = None) -> bool:
    if not expected:
        return True
    given = None
    if header and header[:7].lower() == "bearer ":
        given = header[7:].strip()
    elif query:
        given = query
    return given is not None and secrets.compare_digest(given.encode(), expected.encode())


def _color_of(frame: Any) -> Any:
    color = getattr(frame, "color", None)
    return color if color is not None else frame[..., :3]


def create_app(
    settings: ServeConfig, perception_factory: PerceptionFactory | None = None
) -> FastAPI:
    """Build the service.

    Args:
        settings: :class:`ServeConfig` (limits, token, weights, state folder, replay...).
        perception_factory: ``factory(PerceptionConfig) -> perception``; ``None`` builds
            :class:`~pickpoint.pipeline.HarvestPerception` from ``settings.weights`` with the
            rig and hand-eye files of ``settings``. Tests inject a fake here.

    The model is loaded once, when the app starts (``lifespan``), and shared by every route.
    """
    rig = T_base_camera = None
    if settings.rig_path is not None:
        from pickpoint.rgbd import CameraRig

        rig = CameraRig.load(settings.rig_path)
    if settings.hand_eye_path is not None:
        from pickpoint.rgbd import load_hand_eye

        T_base_camera = load_hand_eye(settings.hand_eye_path)
    factory = perception_factory or default_factory(
        settings.weights, rig, T_base_camera, settings.trust_checkpoint
    )
    engine = Engine(factory, settings.perception, settings.queue_bound)
    hub = Hub(settings.stream_buffer)
    sessions = Sessions(settings.state_dir)
    frames = FrameCache(settings.frame_cache)

    async def process(
        frame: Any,
        source: str = "",
        config: PerceptionConfig | None = None,
        rig: Any = None,
        T: Any = None,
    ) -> dict[str, Any]:
        """Perceive one frame, count it, cache it, publish it; the response document."""
        frame_id = secrets.token_hex(8)
        result = await engine.perceive(frame, source or frame_id, config, rig, T)
        p = engine.perception
        pose = T if T is not None else getattr(p, "T_base_camera", None)
        if sessions.active:  # a harvest-log write (SQLite, synchronous): off the loop
            tally = await asyncio.to_thread(sessions.record, frame_id, result, pose)
        else:
            tally = sessions.record(frame_id, result, pose)
        frames.put(frame_id, _color_of(frame), result)
        message = {"frame_id": frame_id, "result": result.to_dict(), "tally": tally}
        hub.publish(message)
        return message

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        await asyncio.get_running_loop().run_in_executor(None, engine.load)
        log.info("model loaded: %s", engine.describe())
        task = None
        if settings.replay is not None:
            task = asyncio.ensure_future(
                replay_folder(settings.replay, settings.fps, process, settings.replay_loop, rig)
            )
        try:
            yield
        finally:
            if task is not None:
                task.cancel()
                with contextlib.suppress(BaseException):
                    await task
            engine.close()

    app = FastAPI(
        title="pickpoint perception service",
        version="1",
        description="RGB-D frames in, harvest targets out (docs/serve.md).",
        lifespan=lifespan,
    )
    app.state.engine, app.state.hub, app.state.sessions = engine, hub, sessions
    app.state.frames, app.state.settings, app.state.process = frames, settings, process

    # ---- errors -----------------------------------------------------------------------------
    @app.exception_handler(PickpointError)
    async def _pickpoint_error(request: Request, exc: PickpointError) -> JSONResponse:
        headers = None
        if isinstance(exc, QueueFullError):
            headers = {"Retry-After": str(settings.retry_after_s)}
        elif isinstance(exc, AuthError):
            headers = {"WWW-Authenticate": "Bearer"}
        return _error(type(exc).__name__, str(exc), _status(exc), headers)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        parts = []
        for e in exc.errors():
            where = ".".join(str(x) for x in e.get("loc", ()) if x not in ("body", "path", "query"))
            parts.append(f"{where}: {e.get('msg', 'invalid')}" if where else e.get("msg", ""))
        return _error("RequestValidationError", "; ".join(parts) or "invalid request", 422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return _error("HTTPException", str(exc.detail), exc.status_code, exc.headers)

    @app.exception_handler(Exception)
    async def _internal_error(request: Request, exc: Exception) -> JSONResponse:
        log.error("internal error on %s %s", request.method, request.url.path, exc_info=exc)
        return _error(
            "InternalError",
            f"internal error ({type(exc).__name__}); the traceback is in the service's log",
            500,
        )

    # ---- routes -------------------------------------------------------------------------------
    async def require_token(request: Request) -> None:
        if not _token_ok(settings.token, request.headers.get("authorization")):
            raise AuthError("this service needs 'Authorization: Bearer <token>' (missing or wrong)")

    v1 = APIRouter(prefix="/v1", dependencies=[Depends(require_token)])

    @app.get("/", include_in_schema=False)
    async def index() -> Response:
        page = STATIC_DIR / "index.html"
        if not page.is_file():
            return _error("NotFoundError", "the operator page is not installed", 404)
        return FileResponse(page)

    @app.get("/healthz")
    async def healthz() -> dict[str, Any]:
        """Liveness: ``{"status": "ok", "model_loaded": bool}``."""
        return {"status": "ok", "model_loaded": engine.model_loaded}

    @v1.post("/perceive", responses=_PERCEIVE_RESPONSES, openapi_extra=uploads.PERCEIVE_BODY)
    async def perceive(request: Request) -> dict[str, Any]:
        """One RGB-D frame (multipart) -> ``{"frame_id", "overlay_url", "result", "tally"}``."""
        ctype = request.headers.get("content-type", "")
        if not ctype.lower().startswith("multipart/form-data"):
            raise uploads.UnsupportedMediaError(
                f"POST /v1/perceive takes multipart/form-data (fields color [+ depth] or rgbd), "
                f"got content type {ctype or 'none'!r}"
            )
        form = await request.form(
            max_files=len(uploads.FILE_FIELDS), max_fields=len(uploads.TEXT_FIELDS)
        )
        try:
            frame, config, rig, T = await uploads.read_perceive_form(
                form, engine.config, settings.max_pixels, engine.method_of
            )
        finally:
            await form.close()
        message = await process(frame, "", config, rig, T)
        fid = message["frame_id"]
        return {"frame_id": fid, "overlay_url": f"/v1/frames/{fid}/overlay.png",
                "result": message["result"], "tally": message["tally"]}  # fmt: skip

    @v1.get("/frames/{frame_id}/overlay.png", response_class=Response,
            responses={200: {"content": {"image/png": {}}}})  # fmt: skip
    def overlay(frame_id: str) -> Response:
        """PNG overlay (boxes, points, order) of a recent frame."""
        import cv2

        from pickpoint.pipeline.overlay import draw_result

        if not FRAME_ID_PATTERN.fullmatch(frame_id):
            raise ConfigError(f"frame_id: expected 16 hex digits, got {frame_id[:40]!r}")
        item = frames.get(frame_id)
        if item is None:
            raise NotFoundError(
                f"frame_id: no recent frame {frame_id!r} (the last {frames.size} are kept)"
            )
        color, result = item
        image = draw_result(color, result)
        ok, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        if not ok:
            raise RuntimeError("PNG encoding of the overlay failed")
        return Response(png.tobytes(), media_type="image/png")

    @v1.get("/models")
    async def models() -> dict[str, Any]:
        """Packaged weights per method, the methods, and the loaded model."""
        from pickpoint.pipeline.methods import method_names
        from pickpoint.pipeline.weights import SHIPPED_WEIGHTS

        pkg = Path(__file__).resolve().parents[1] / "weights"
        shipped = [{"method": m, "file": f, "available": (pkg / f).is_file(), "model_card": card}
                   for m, (f, _, card) in SHIPPED_WEIGHTS.items()]  # fmt: skip
        return {"loaded": engine.describe(), "methods": method_names(), "weights": shipped,
                "configured_weights": Path(str(settings.weights)).name}  # fmt: skip

    def view() -> dict[str, Any]:
        """The settings document; ``conf`` is the loaded method's final threshold."""
        return settings_view(engine.config, engine.describe()["method"], engine.operating_point())

    @v1.get("/settings")
    async def get_settings() -> dict[str, Any]:
        """``{"working_distance_m": [near, far], "conf", "conf_source", "method", "ordering"}``."""
        return view()

    @v1.put("/settings", openapi_extra=_SETTINGS_BODY)
    async def put_settings(request: Request) -> dict[str, Any]:
        """Change settings (any subset of the keys); 422 naming a refused one."""
        data = await _json_body(request)
        before = view()
        new = apply_settings(engine.config, data, engine.method_of)
        if new.method != engine.config.method:
            await engine.prepare_method(new)
            # again, with the new method loaded: its threshold option, over its model's own
            new = apply_settings(engine.config, data, engine.method_of)
        engine.set_config(new)
        after = view()
        changed = {k: (before[k], after[k]) for k in after if before[k] != after[k]}
        log.info("settings changed by %s: %s", request.client.host if request.client else "?",
                 changed or "nothing")  # fmt: skip
        return after

    @v1.post("/session/start")
    async def session_start() -> dict[str, Any]:
        """Open a harvest session (409 while one is active)."""
        info = engine.describe()
        await asyncio.to_thread(sessions.start, info["method"] or "unknown", info["model"], view())
        return await asyncio.to_thread(sessions.state)

    @v1.post("/session/stop")
    async def session_stop() -> dict[str, Any]:
        """End the active session (409 when none is)."""
        return await asyncio.to_thread(sessions.stop)

    @v1.get("/session")
    async def session_state() -> dict[str, Any]:
        """``{"active", "session_id", "frames", "targets", "tally", "success"}``."""
        return await asyncio.to_thread(sessions.state)

    app.include_router(v1)

    @app.websocket("/v1/stream")
    async def stream(websocket: WebSocket) -> None:
        """Results as frames are processed: ``{"frame_id", "result", "tally", "dropped"}``."""
        header = websocket.headers.get("authorization")
        if not _token_ok(settings.token, header, websocket.query_params.get("access_token")):
            denial = _error("AuthError", "this stream needs 'Authorization: Bearer <token>' "
                            "(or ?access_token=<token>)", 401)  # fmt: skip
            try:
                await websocket.send_denial_response(denial)
            except RuntimeError:  # server without the denial extension
                await websocket.close(code=1008)
            return
        await websocket.accept()
        sub = hub.subscribe()
        try:
            await pump(websocket, sub)
        finally:
            hub.unsubscribe(sub)

    app.mount("/static", StaticFiles(directory=STATIC_DIR, check_dir=False), name="static")
    app.add_middleware(uploads.BodyLimit, limit=settings.max_upload_bytes)
    if settings.cors_origins:
        from fastapi.middleware.cors import CORSMiddleware

        app.add_middleware(
            CORSMiddleware,
            allow_origins=list(settings.cors_origins),
            allow_methods=["GET", "POST", "PUT"],
            allow_headers=["Authorization", "Content-Type"],
        )
    app.openapi = _openapi_with_result(app)  # type: ignore[method-assign]
    return app


async def _json_body(request: Request) -> Any:
    raw = await request.body()
    try:
        return json.loads(raw or b"null")
    except ValueError as exc:
        raise ConfigError(f"settings: the body is not valid JSON ({exc})") from None


# ---- OpenAPI: the multipart body, the settings body and the HarvestResult v2 schema ----------
_PERCEIVE_RESPONSES: dict[int | str, dict[str, Any]] = {200: {"content": {"application/json": {
    "schema": {"$ref": "#/components/schemas/PerceiveResponse"}}}}}  # fmt: skip
_SETTINGS_BODY = {"requestBody": {"required": True, "content": {"application/json": {"schema": {
    "type": "object", "additionalProperties": False,
    "properties": {
        "working_distance_m": {"type": "array", "items": {"type": "number"}, "minItems": 2,
                               "maxItems": 2},
        "conf": {"description": "final threshold of the loaded method; \"model\": its own",
                 "oneOf": [{"type": "number", "minimum": 0, "maximum": 1}, {"const": "model"}]},
        "method": {"type": ["string", "null"]},
        "ordering": {"type": "string"},
    },
}}}}}  # fmt: skip


def _openapi_with_result(app: FastAPI):
    """``app.openapi`` that adds ``HarvestResult`` (:func:`pickpoint.pipeline.json_schema`,
    its ``$defs`` hoisted to ``components/schemas``) and ``PerceiveResponse``."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        from fastapi.openapi.utils import get_openapi

        from pickpoint.pipeline import json_schema

        doc = get_openapi(title=app.title, version=app.version, description=app.description,
                          routes=app.routes)  # fmt: skip
        schema = json.loads(json.dumps(json_schema()).replace('"#/$defs/',
                            '"#/components/schemas/HarvestResult_'))  # fmt: skip
        comps = doc.setdefault("components", {}).setdefault("schemas", {})
        for name, sub in schema.pop("$defs", {}).items():
            comps[f"HarvestResult_{name}"] = sub
        schema.pop("$schema", None)
        comps["HarvestResult"] = schema
        comps["PerceiveResponse"] = {
            "type": "object", "required": ["frame_id", "overlay_url", "result", "tally"],
            "properties": {
                "frame_id": {"type": "string", "pattern": f"^{FRAME_ID_PATTERN.pattern}$"},
                "overlay_url": {"type": "string"},
                "result": {"$ref": "#/components/schemas/HarvestResult"},
                "tally": {"type": "object", "additionalProperties": {"type": "integer"}},
            },
        }  # fmt: skip
        app.openapi_schema = doc
        return doc

    return openapi
