"""``pickpoint serve``: the HTTP/WebSocket perception service and the operator page.

Binds ``127.0.0.1:8000`` by default. Any other host needs a bearer token (``--token`` or the
environment variable ``PICKPOINT_TOKEN``): the command refuses to start without one and says
so. docs/serve.md lists the routes and the safety rules.

Registration is cheap: FastAPI, uvicorn and torch are imported inside the handler.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def _cmd_serve(args: argparse.Namespace) -> int:
    from pickpoint.pipeline.config import PerceptionConfig
    from pickpoint.serve.config import ServeConfig

    base = PerceptionConfig.load(args.config) if args.config else PerceptionConfig()
    if args.method:
        from pickpoint.serve.config import apply_settings

        base = apply_settings(base, {"method": args.method})
    settings = ServeConfig(
        host=args.host,
        port=args.port,
        token=args.token or ServeConfig.token_from_env(),
        max_upload_bytes=int(args.max_upload_mb * 2**20),
        max_pixels=args.max_pixels,
        queue_bound=args.queue,
        cors_origins=tuple(args.cors_origin or ()),
        weights=args.weights,
        trust_checkpoint=args.trust_checkpoint,
        perception=base,
        rig_path=Path(args.rig) if args.rig else None,
        hand_eye_path=Path(args.hand_eye) if args.hand_eye else None,
        state_dir=Path(args.state_dir),
        replay=Path(args.replay) if args.replay else None,
        fps=args.fps,
    )
    settings.check_exposure()
    if settings.replay is not None and not settings.replay.is_dir():
        from pickpoint.errors import FileFormatError

        raise FileFormatError(f"--replay {settings.replay}: not a folder of frames")
    import logging

    import uvicorn

    log = logging.getLogger("pickpoint.serve")  # settings changes, model loads, replay skips
    if not log.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s:     pickpoint.serve: %(message)s"))
        log.addHandler(handler)
    log.setLevel(args.log_level.upper())

    from pickpoint.serve.app import create_app

    app = create_app(settings)
    app.state.engine.load()  # a bad checkpoint fails here, as one line, before binding
    auth = "bearer token required" if settings.token else "no token (loopback only)"
    print(f"pickpoint serve: http://{settings.host}:{settings.port}/ ({auth}); Ctrl-C stops")
    uvicorn.run(app, host=settings.host, port=settings.port, log_level=args.log_level)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pickpoint serve`` to the top-level sub-commands."""
    p = subparsers.add_parser(
        "serve",
        help="HTTP/WebSocket perception service with the operator page",
        description="Serve the perception model over HTTP and WebSocket (POST /v1/perceive, "
        "WS /v1/stream, sessions, settings) and the operator page (docs/serve.md). Binds "
        "127.0.0.1; another --host needs --token (or PICKPOINT_TOKEN).",
    )
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    p.add_argument("--token", default=None, help="bearer token (default: $PICKPOINT_TOKEN)")
    p.add_argument("--weights", default="default", help="checkpoint, or 'default' (shipped)")
    p.add_argument("--method", default=None, help="post-processing method (starbl, ctd, ...)")
    p.add_argument("--config", default=None, help="PerceptionConfig YAML")
    p.add_argument("--rig", default=None, help="camera rig YAML/JSON for frames without one")
    p.add_argument("--hand-eye", default=None, help="T_base_camera YAML/JSON (metres)")
    p.add_argument("--trust-checkpoint", action="store_true", help="load --weights with full trust")
    p.add_argument("--replay", default=None, metavar="FOLDER", help="replay frames to /v1/stream")
    p.add_argument("--fps", type=float, default=5.0, help="replay rate, frames/s (default 5)")
    p.add_argument("--state-dir", default="runs/serve", help="folder of the session log")
    p.add_argument("--max-upload-mb", type=float, default=32.0, help="request body limit, MiB")
    p.add_argument("--max-pixels", type=int, default=25_000_000, help="image size limit, pixels")
    p.add_argument("--queue", type=int, default=8, help="requests queued before 503 (default 8)")
    p.add_argument("--cors-origin", action="append", default=None, metavar="ORIGIN",
                   help="allow this origin by CORS (repeatable; default: CORS off)")  # fmt: skip
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    p.set_defaults(func=_cmd_serve)
