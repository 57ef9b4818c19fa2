"""Harvest sessions of the service: Start / Stop as on seed 002's GUI (Fig. 3), kept in the
harvest log (:mod:`pickpoint.robot.harvest.log`, seed 002 §3.4).

``POST /v1/session/start`` opens a session in ``<state_dir>/serve-harvest.db``; while it is
active every processed frame (uploads and the replayed stream) is logged with its targets
(class name, confidence and the primary point in the base frame, metres; targets without a
finite 3D point are counted but not logged, as the log stores only located targets).
``GET /v1/session`` answers the frame and target counts, the yield tally by class and the
picking success so far (attempts logged into the same session by the robot,
:func:`pickpoint.robot.harvest.report.session_table`).

The tally counts targets by class name over the frames seen - of the active session, or of
the whole process while none is active. Like ``pickpoint detect``'s yield tally, it adds up
per-frame counts: a bunch seen in three frames counts three times (there is no tracking).
"""

from __future__ import annotations

import threading
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, PickpointError

__all__ = ["LOG_FILE", "SessionConflictError", "Sessions", "class_counts"]

#: File name of the service's harvest log in its state folder.
LOG_FILE = "serve-harvest.db"


class SessionConflictError(PickpointError):
    """Start while a session is active, or stop while none is (HTTP 409)."""

    status_code = 409


def class_counts(result: Any) -> dict[str, int]:
    """Targets of one result by class name, e.g. ``{"pickable": 2, "non-pickable": 1}``."""
    return dict(Counter(result.class_names()))


class Sessions:
    """Session state of one service process, backed by a :class:`HarvestLog` file.

    Thread-safe: each operation opens the log, writes or reads, and closes it again (SQLite
    connections belong to the thread that made them; the routes run on several).
    """

    def __init__(self, state_dir: str | Path) -> None:
        self.state_dir = Path(state_dir)
        self._lock = threading.Lock()
        self.session_id: int | None = None
        self.frames = 0
        self.targets = 0
        self.tally: Counter[str] = Counter()

    @property
    def path(self) -> Path:
        return self.state_dir / LOG_FILE

    def _log(self) -> Any:
        from pickpoint.robot.harvest.log import HarvestLog

        try:
            self.state_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(
                f"{self.state_dir}: cannot create the state folder ({exc.strerror or exc})"
            ) from None
        return HarvestLog(self.path)

    @property
    def active(self) -> bool:
        return self.session_id is not None

    def start(self, method: str, model: str | None, config: dict[str, Any]) -> int:
        """Open a session; its tally and counts start from zero."""
        with self._lock:
            if self.session_id is not None:
                raise SessionConflictError(
                    f"session {self.session_id} is already active; stop it first"
                )
            with self._log() as log:
                self.session_id = log.start_session(method, model=model, config=config,
                                                    note="pickpoint serve")  # fmt: skip
            self.frames = self.targets = 0
            self.tally = Counter()
            return self.session_id

    def stop(self) -> dict[str, Any]:
        """End the active session; returns its final state."""
        with self._lock:
            if self.session_id is None:
                raise SessionConflictError("no session is active; start one first")
            with self._log() as log:
                log.end_session(self.session_id)
            state = self._state(self.session_id)
            self.session_id = None
            state["active"] = False
            return state

    def record(self, frame_id: str, result: Any, T_base_camera: Any = None) -> dict[str, int]:
        """Count (and, in a session, log) one frame's result; returns the tally so far."""
        counts = class_counts(result)
        with self._lock:
            self.frames += 1
            self.targets += len(result)
            self.tally.update(counts)
            if self.session_id is not None:
                with self._log() as log:
                    row = log.add_frame(self.session_id, frame_id, T_base_camera=T_base_camera)
                    log.add_targets(row, _target_rows(result))
            return dict(sorted(self.tally.items()))

    def _state(self, session_id: int | None) -> dict[str, Any]:
        success = {"attempts": 0, "successes": 0, "rate": None}
        if session_id is not None:
            from pickpoint.robot.harvest.report import session_table

            with self._log() as log:
                table = session_table(log, session_id)
            rate = table["success_rate_pct"]
            success = {
                "attempts": table["attempts"],
                "successes": table["successes_within_two"],
                "rate": None if rate is None else rate / 100.0,
            }
        return {
            "active": session_id is not None,
            "session_id": session_id,
            "frames": self.frames,
            "targets": self.targets,
            "tally": dict(sorted(self.tally.items())),
            "success": success,
        }

    def state(self) -> dict[str, Any]:
        """The ``GET /v1/session`` document (``success.rate`` a fraction in [0, 1] or null)."""
        with self._lock:
            return self._state(self.session_id)


def _target_rows(result: Any) -> list[dict[str, Any]]:
    """Located targets of a result as harvest-log rows (primary point, base frame, metres)."""
    names = result.class_names()
    xyz = np.asarray(result.xyz_base, dtype=np.float64)
    rows = []
    for i in range(len(result)):
        if not np.all(np.isfinite(xyz[i])):
            continue
        diameter = result.attributes.get("diameter_m")
        d = None if diameter is None else float(diameter[i])
        rows.append({
            "target_index": i,
            "kind": names[i],
            "score": float(result.confidence[i]),
            "point_base_m": tuple(float(v) for v in xyz[i]),
            "diameter_m": d if d is not None and np.isfinite(d) else None,
        })  # fmt: skip
    return rows
