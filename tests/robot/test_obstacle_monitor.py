"""The stop/slow/go monitor: seed 002 §2.2.1 zones, hysteresis, blind state, input checks."""

import numpy as np
import pytest

from pickpoint.errors import DTypeError, ShapeError
from pickpoint.rgbd import Intrinsics
from pickpoint.robot.obstacles import (
    AisleScene,
    ObstacleConfig,
    ObstacleMonitor,
    aisle_sequence,
    box_object,
    evaluate_monitor,
    render_scene,
    tof30_intrinsics,
)

INTR = tof30_intrinsics()
CFG = ObstacleConfig(stop_release_frames=4, slow_release_frames=3)


@pytest.fixture(scope="module")
def frames():
    """One rendered frame per situation: clear aisle, a box in the red and the yellow zone."""
    out = {}
    for name, objects in (
        ("clear", ()),
        ("red", (box_object(0.8, 0.0, (0.1, 0.1, 0.1), rgb=(200, 40, 40)),)),
        ("yellow", (box_object(1.6, 0.0, (0.1, 0.1, 0.1), rgb=(200, 40, 40)),)),
    ):
        color, depth, _ = render_scene(AisleScene(objects=objects), np.random.default_rng(1))
        out[name] = (color, depth)
    return out


def _run(monitor, frames, names):
    return [monitor.update(*frames[n]) for n in names]


def test_zones_give_commands(frames):
    m = ObstacleMonitor(CFG, INTR)
    assert m.update(*frames["clear"]).command == "go"
    m.reset()
    dec = m.update(*frames["yellow"])
    assert (dec.command, dec.zone) == ("slow", "yellow")
    assert "at 1.6" in dec.reason and dec.obstacles[0].distance_m == pytest.approx(1.6, abs=0.05)
    m.reset()
    dec = m.update(*frames["red"], timestamp=12.5)
    assert (dec.command, dec.zone, dec.blind) == ("stop", "red", False)
    assert dec.timestamp == 12.5 and dec.latency_s > 0


def test_escalation_is_immediate(frames):
    m = ObstacleMonitor(CFG, INTR)
    cmds = [d.command for d in _run(m, frames, ["clear", "yellow", "red"])]
    assert cmds == ["go", "slow", "stop"]
    m.reset()
    assert [d.command for d in _run(m, frames, ["clear", "red"])] == ["go", "stop"]


def test_stop_is_held_for_n_minus_1_clear_frames(frames):
    m = ObstacleMonitor(CFG, INTR)
    decs = _run(m, frames, ["red", "red"] + ["clear"] * 5)
    cmds = [d.command for d in decs]
    n = CFG.stop_release_frames
    assert cmds == ["stop", "stop"] + ["stop"] * (n - 1) + ["go"] * (5 - n + 1)
    assert "holding stop (1/4 frames)" in decs[2].reason
    assert "stop released after 4 frames" in decs[2 + n - 1].reason
    assert all(d.raw_command == "go" for d in decs[2:])


def test_stop_releases_to_slow_then_go(frames):
    m = ObstacleMonitor(CFG, INTR)
    names = ["red"] + ["yellow", "clear", "clear", "clear"] + ["clear"] * 3
    cmds = [d.command for d in _run(m, frames, names)]
    # 4 frames below stop, the worst of them yellow -> slow; then 3 clear frames -> go
    assert cmds == ["stop", "stop", "stop", "stop", "slow", "slow", "slow", "go"]


def test_flicker_between_zones_holds_the_severe_level(frames):
    m = ObstacleMonitor(CFG, INTR)
    cmds = [d.command for d in _run(m, frames, ["red", "clear", "red", "clear", "red", "clear"])]
    assert cmds == ["stop"] * 6
    m.reset()
    cmds = [d.command for d in _run(m, frames, ["yellow", "clear"] * 4)]
    assert cmds == ["slow"] * 8


def test_blind_frame_stops_never_goes(frames):
    m = ObstacleMonitor(CFG, INTR)
    color = frames["clear"][0]
    dec = m.update(color, np.zeros((480, 640), np.uint16))
    assert (dec.command, dec.zone, dec.blind) == ("stop", "unknown", True)
    assert dec.reason.startswith("sensor blind")
    half = frames["clear"][1].copy()
    half[240:] = 0  # the near floor gives no return: still blind
    m.reset()
    assert m.update(color, half).reason.startswith("sensor blind")
    # blind is a stop like any other: released only after clear frames
    cmds = [d.command for d in _run(m, frames, ["clear"] * 4)]
    assert cmds == ["stop", "stop", "stop", "go"]


def test_driving_towards_a_box_slows_then_stops():
    rng = np.random.default_rng(0)
    box = box_object(2.35, 0.0, (0.1, 0.1, 0.1), rgb=(220, 200, 40))  # 5 cm off the boundaries
    seq = aisle_sequence(rng, 16, speed_m_s=1.0, fps=10.0, scene=AisleScene(objects=(box,)))
    m = ObstacleMonitor(CFG, INTR)
    got = [(t.command, m.update(c, d).command) for c, d, t in seq]
    assert [g for _, g in got] == [t for t, _ in got]
    assert [g for _, g in got][:3] == ["go"] * 3 and got[-1][1] == "stop"


def test_bad_inputs_raise_and_leave_state(frames):
    m = ObstacleMonitor(CFG, INTR)
    m.update(*frames["red"])
    color, depth = frames["clear"]
    with pytest.raises(ShapeError, match="register depth to colour"):
        m.update(color, depth[:, :-1])
    with pytest.raises(DTypeError, match="uint16"):
        m.update(color, depth.astype(np.int32))
    with pytest.raises(ShapeError, match=r"\(H, W, 3\)"):
        m.update(color[..., :2], depth)
    with pytest.raises(DTypeError, match="timestamp"):
        m.update(color, depth, timestamp="now")
    small = ObstacleMonitor(CFG, Intrinsics(230, 230, 159.5, 119.5, 320, 240))
    with pytest.raises(ShapeError, match="intrinsics are for 320x240"):
        small.update(color, depth)
    with pytest.raises(ShapeError, match="Intrinsics"):
        ObstacleMonitor(CFG, object())
    assert m.command == "stop"


def test_evaluate_monitor_bars_on_30_frames():
    """Seed 002 §2.2.1 on generated drop tests: every >= 2 cm object within 2 m detected in its
    zone and no sub-2 cm object triggering a stop."""
    rep = evaluate_monitor(n_frames=30, seed=0)
    for zone in ("red", "yellow"):
        assert rep.zones[zone]["total"] > 5
        assert rep.zones[zone]["missed"] == 0 and rep.zones[zone]["wrong"] == {}
    assert rep.small_total > 10 and rep.small_stop == 0
    assert all(rep.bars.values())
    assert rep.frames_wrong == 0
    d = rep.to_dict()
    assert d["must_detect_errors"] == 0 and d["latency_ms"]["median"] > 0
    assert "| red |" in rep.to_markdown() and "**pass**" in rep.to_markdown()
