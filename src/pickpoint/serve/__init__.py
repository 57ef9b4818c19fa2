"""The perception service: HTTP/WebSocket API (FastAPI + uvicorn) and the operator page.

Seed 001 ships its detector as a desktop tool (Fig. 14) and seed 002 drives the harvest from a
GUI with Start / Stop / Settings over TCP/IP links (Fig. 3). ``pickpoint serve`` offers the same
to any client on the robot's network: ``POST /v1/perceive`` returns the HarvestResult v2 JSON
of a frame, ``WS /v1/stream`` pushes results as frames are processed, and sessions are kept in
the harvest log. docs/serve.md documents every route and the safety rules.

Importing this package does not import FastAPI; :func:`create_app` does.
"""

from __future__ import annotations

from typing import Any

from pickpoint.serve.config import ServeConfig

__all__ = ["ServeConfig", "create_app"]


def create_app(settings: ServeConfig, perception_factory: Any = None) -> Any:
    """:func:`pickpoint.serve.app.create_app` (imports FastAPI on first use)."""
    from pickpoint.serve.app import create_app as build

    return build(settings, perception_factory)
