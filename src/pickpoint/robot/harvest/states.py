"""The harvest planner's states and allowed transitions (docs/robot.md, "States and
transitions"); :class:`~pickpoint.robot.harvest.planner.PickPlanner` walks them."""

from __future__ import annotations

from enum import Enum

__all__ = ["TRANSITIONS", "State"]


class State(Enum):
    """The planner's states (docs/robot.md, "States and transitions")."""

    PREGRASP = "pregrasp"  # refusal checks, then move to the pre-grasp pose on the approach line
    OPEN = "open"  # open to diameter + margin
    APPROACH = "approach"  # straight line to the grasp pose
    GRIP = "grip"  # force-limited close
    TWIST_PULL = "twist_pull"  # fruit: turn while pulling back along the approach line
    CUT = "cut"  # bunch: cut the held peduncle
    CHECK = "check"  # success judgement from the force readings
    RETREAT = "retreat"  # back to the pre-grasp pose (release on failure)
    DONE = "done"  # picked
    GIVE_UP = "give_up"  # no (further) attempt on this target


_S = State
#: Allowed transitions; the planner refuses any other (a programming error).
TRANSITIONS: dict[State, frozenset[State]] = {
    _S.PREGRASP: frozenset({_S.OPEN, _S.RETREAT, _S.GIVE_UP}),
    _S.OPEN: frozenset({_S.APPROACH, _S.RETREAT, _S.GIVE_UP}),
    _S.APPROACH: frozenset({_S.GRIP, _S.RETREAT, _S.GIVE_UP}),
    _S.GRIP: frozenset({_S.TWIST_PULL, _S.CUT, _S.RETREAT, _S.GIVE_UP}),
    _S.TWIST_PULL: frozenset({_S.CHECK, _S.RETREAT, _S.GIVE_UP}),
    _S.CUT: frozenset({_S.CHECK, _S.RETREAT, _S.GIVE_UP}),
    _S.CHECK: frozenset({_S.RETREAT, _S.GIVE_UP}),
    _S.RETREAT: frozenset({_S.DONE, _S.PREGRASP, _S.GIVE_UP}),
    _S.DONE: frozenset(),
    _S.GIVE_UP: frozenset(),
}
