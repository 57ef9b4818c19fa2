"""Colour/depth pairing of a recording by header stamp, read without deserialising images.

:func:`pair_stamps`: nearest neighbour within the tolerance, each message used once, closest
pairs first (the unpaired ones are counted by the caller). ``_header`` reads the stamp and
``frame_id`` of a serialised message that starts with ``std_msgs/Header`` (ROS 1 or CDR),
which is all :class:`~pickpoint.rgbd.sources.rosbag.RosbagSource`'s first pass decodes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

__all__ = ["pair_stamps"]

#: Pairing candidates kept per colour message (the nearest depth messages in the window).
_MAX_CANDIDATES = 8


def _header(raw: bytes, is2: bool) -> tuple[int, str]:
    """(stamp_ns, frame_id) of a serialised message that starts with ``std_msgs/Header``,
    read from the bytes without deserialising the image."""
    if is2:  # CDR: 4-byte encapsulation, int32 sec, uint32 nanosec, string (len incl. NUL)
        e = "<" if raw[1] & 1 else ">"
        sec, nsec, n = struct.unpack_from(e + "iII", raw, 4)
        frame = raw[16 : 16 + max(n - 1, 0)]
    else:  # ROS 1: uint32 seq, uint32 secs, uint32 nsecs, string (len, no NUL)
        _, sec, nsec, n = struct.unpack_from("<IIII", raw, 0)
        frame = raw[16 : 16 + n]
    if len(frame) != max(n - 1 if is2 else n, 0):
        raise ValueError("header cut short")
    return sec * 1_000_000_000 + nsec, frame.decode("utf-8")


def pair_stamps(
    color: np.ndarray | list[int], depth: np.ndarray | list[int], tolerance_ns: int
) -> dict[int, int]:
    """Pair colour and depth stamps: ``{colour index: depth index}``.

    Nearest neighbour within ``tolerance_ns``, each message used at most once; candidate pairs
    are taken closest first (ties: earlier colour, then earlier depth), so a depth message
    between two colour frames goes to the closer one.

    Example:
        >>> pair_stamps([0, 100, 200], [5, 190], 20)
        {0: 0, 2: 1}
    """
    c = np.asarray(color, dtype=np.int64)
    d = np.asarray(depth, dtype=np.int64)
    if not c.size or not d.size:
        return {}
    order = np.argsort(d, kind="stable")
    ds = d[order]
    lo = np.searchsorted(ds, c - tolerance_ns, "left")
    hi = np.searchsorted(ds, c + tolerance_ns, "right")
    cand: list[tuple[int, int, int]] = []
    for i in range(c.size):
        js = range(int(lo[i]), int(hi[i]))
        if len(js) > _MAX_CANDIDATES:
            js = sorted(js, key=lambda j, i=i: abs(int(c[i]) - int(ds[j])))[:_MAX_CANDIDATES]
        cand.extend((abs(int(c[i]) - int(ds[j])), i, int(order[j])) for j in js)
    cand.sort()
    pairs: dict[int, int] = {}
    used: set[int] = set()
    for _, i, j in cand:
        if i not in pairs and j not in used:
            pairs[i] = j
            used.add(j)
    return pairs


@dataclass(frozen=True)
class _Msg:
    """A colour or depth message found by the first pass."""

    key: tuple[int, int]  # (log time ns, index among messages of the topic at that log time)
    stamp: int
    frame: str
