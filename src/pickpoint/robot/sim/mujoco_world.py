"""A MuJoCo harvest scene: hanging fruits, leaves, and a mocap-driven two-finger gripper.

The world of the physics side of the harvest loop (seed 002 §2.4; docs/robot.md, "The MuJoCo
simulation"). It is built as MJCF text in code and stepped with MuJoCo's Python bindings
(``mujoco.MjModel.from_xml_string``, ``mujoco.MjData``, ``mujoco.mj_step``); nothing renders.

Model (metres, newtons, seconds, kilograms; base frame = MuJoCo world frame, z up):

* **Fruits**: free bodies with a sphere geom (friction 1.0, soft contacts). Each hangs on a
  ``connect`` equality constraint anchored at its centre (the pedicel's hold on the fruit): a
  ball joint that lets the fruit turn freely but pulls it back to its rest point like a spring
  of about ``PEDICEL_STIFFNESS_N_M`` (a soft constraint, ``solref`` negative = direct stiffness).
* **Detachment model**: every step the world reads the pedicel tension (the norm of the
  constraint force of the fruit's equality rows in ``data.efc_force``, newtons) and the fruit's
  twist (the largest rotation angle from its rest orientation so far, degrees). When the twist
  has exceeded ``detach_twist_deg`` AND the tension exceeds ``detach_force_n`` it deactivates
  the constraint (``data.eq_active[i] = 0``): the fruit is off and falls or stays in the grip.
* **Plant** (obstacles): leaves as thin static boxes (:class:`SimLeaf`), stems, petioles and
  the bunches' stalks as static capsules (:class:`SimStem`). They are rigid - a conservative
  stand-in for soft foliage - and collide with the hand only (collision bits: hand 1, fruit 2,
  plant 4; a fruit resting against a leaf of the generated scene is not pushed).
* **Gripper**: a free body ``hand`` welded (a stiff ``weld`` equality) to the mocap body
  ``target`` that the arm moves, so that the hand has real velocities and its contacts real
  friction (a mocap body itself teleports: zero velocity, no friction drag). Its frame is the
  TCP frame of the protocol (origin midway
  between the finger pads' centres, z = approach, fingers closing along x). Two finger bodies
  on slide joints along +-x, each driven by a position actuator whose ``forcerange`` limits the
  finger force (the grip cap), a ``<touch>`` sensor on each pad (``cutoff`` = sensor range).

Randomness: ``seed`` draws the per-fruit detachment thresholds that a :class:`SimFruit` leaves
as None (a ``numpy.random.Generator``); same seed, same thresholds, same physics (MuJoCo is
deterministic on one machine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.robot.harvest.geometry import DEFAULT_GRIPPER

__all__ = ["PEDICEL_STIFFNESS_N_M", "HarvestWorld", "SimFruit", "SimLeaf", "SimStem"]

#: Target spring rate of the pedicel constraint (N/m): ~7 N after a 7.5 cm pull.
PEDICEL_STIFFNESS_N_M = 100.0
#: Constraint impedance used for the pedicel (solimp d, constant): K = d/(1-d) * k * m.
_PEDICEL_IMP = 0.9
#: Seeded ranges of the detachment thresholds (ours; seed 002 gives none).
TWIST_RANGE_DEG = (40.0, 70.0)
FORCE_RANGE_N = (1.5, 3.0)

_PAD_HALF = DEFAULT_GRIPPER.pad_half_m  # (x thickness, y width, z length) half sizes
_PAD_Z = DEFAULT_GRIPPER.pad_z_m  # pad centre along z: the pad spans z in [-0.06, 0.015]
#: contype / conaffinity bits: the hand touches fruits and plant, fruits touch each other.
_HAND, _FRUIT, _PLANT = 1, 2, 4
_PALM = DEFAULT_GRIPPER.palm_half_m


@dataclass(frozen=True)
class SimFruit:
    """One simulated fruit (a cherry tomato by default).

    Attributes:
        centre_m: (3,) rest position of the centre in the base frame, metres.
        radius_m: sphere radius, metres.
        mass_kg: mass, kilograms (~0.015 for a cherry tomato).
        pedicel_m: (3,) where the pedicel leaves the vine (documentation and pull direction
            only; default 3 cm above the centre). The constraint acts at the centre.
        detach_twist_deg: twist needed to detach, degrees; None: drawn from
            :data:`TWIST_RANGE_DEG` by the world's seed.
        detach_force_n: pedicel tension needed to detach, newtons; None: drawn from
            :data:`FORCE_RANGE_N`.
        friction: sliding friction coefficient of the skin.
        rgba: colour for pictures (red: ripe), RGBA in [0, 1].
    """

    centre_m: tuple[float, float, float]
    radius_m: float = 0.0125
    mass_kg: float = 0.015
    pedicel_m: tuple[float, float, float] | None = None
    detach_twist_deg: float | None = None
    detach_force_n: float | None = None
    friction: float = 1.0
    rgba: tuple[float, float, float, float] = (0.8, 0.1, 0.08, 1.0)

    def __post_init__(self) -> None:
        c = np.asarray(self.centre_m, dtype=np.float64)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ConfigError(f"SimFruit.centre_m must be 3 finite metres, got {self.centre_m!r}")
        if not 0.002 < self.radius_m < 0.2:
            raise ConfigError(f"SimFruit.radius_m must be in (0.002, 0.2) m, got {self.radius_m}")
        if not 0.0 < self.mass_kg < 2.0:
            raise ConfigError(f"SimFruit.mass_kg must be in (0, 2) kg, got {self.mass_kg}")
        for name in ("detach_twist_deg", "detach_force_n"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"SimFruit.{name} must be >= 0 or None, got {v!r}")


@dataclass(frozen=True)
class SimLeaf:
    """A leaf as a thin static box: centre (3,) m, half sizes (3,) m, rotation (3, 3)."""

    centre_m: tuple[float, float, float]
    half_size_m: tuple[float, float, float] = (0.001, 0.03, 0.03)
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3), repr=False)


@dataclass(frozen=True)
class SimStem:
    """A static capsule (a stem, petiole or bunch stalk): end points (3,) m, radius m."""

    a_m: tuple[float, float, float]
    b_m: tuple[float, float, float]
    radius_m: float = 0.005

    def __post_init__(self) -> None:
        a, b = np.asarray(self.a_m, dtype=float), np.asarray(self.b_m, dtype=float)
        if a.shape != (3,) or b.shape != (3,) or not np.all(np.isfinite(np.r_[a, b])):
            raise ConfigError(f"SimStem ends must be 3 finite metres, got {self.a_m}, {self.b_m}")
        if not 0.0 < self.radius_m < 0.1:
            raise ConfigError(f"SimStem.radius_m must be in (0, 0.1) m, got {self.radius_m!r}")


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def _v(a) -> str:
    return " ".join(f"{float(x):.9g}" for x in a)


class HarvestWorld:
    """The MuJoCo scene (see the module docstring).

    Args:
        fruits: the :class:`SimFruit` list (index = fruit id).
        leaves: :class:`SimLeaf` obstacles.
        stems: :class:`SimStem` obstacles.
        seed: seeds the thresholds a fruit leaves as None.
        timestep: physics step, seconds (0.002).
        max_width_m: widest finger opening, metres (the gripper's ``max_width_m``).
        sensor_range_n: touch sensor range (``cutoff``), newtons.
        hand_pose: (4, 4) initial ``T_base_gripper`` (default: z along base x at (0.3, 0, 0.4)).
        settle_s: simulated seconds run at construction so the fruits sag to rest.

    Attributes:
        model, data: the ``mujoco.MjModel`` / ``mujoco.MjData``.
        fruits: the fruits with their thresholds filled in.
        time_s: simulated time, seconds.
    """

    def __init__(
        self,
        fruits: list[SimFruit] | tuple[SimFruit, ...],
        leaves: list[SimLeaf] | tuple[SimLeaf, ...] = (),
        seed: int = 0,
        stems: list[SimStem] | tuple[SimStem, ...] = (),
        timestep: float = 0.002,
        max_width_m: float = 0.08,
        sensor_range_n: float = 20.0,
        hand_pose: np.ndarray | None = None,
        settle_s: float = 0.3,
    ) -> None:
        if not 1e-4 <= timestep <= 0.01:
            raise ConfigError(f"timestep must be in [1e-4, 0.01] s, got {timestep!r}")
        rng = np.random.default_rng(seed)
        filled = []
        for f in fruits:
            tw, fo = rng.uniform(*TWIST_RANGE_DEG), rng.uniform(*FORCE_RANGE_N)
            filled.append(
                replace(
                    f,
                    detach_twist_deg=tw if f.detach_twist_deg is None else f.detach_twist_deg,
                    detach_force_n=fo if f.detach_force_n is None else f.detach_force_n,
                    pedicel_m=f.pedicel_m or tuple(np.add(f.centre_m, (0.0, 0.0, 0.03))),
                )
            )
        self.fruits: list[SimFruit] = filled
        self.leaves, self.stems = list(leaves), list(stems)
        self.max_width_m, self.sensor_range_n = float(max_width_m), float(sensor_range_n)
        if hand_pose is None:
            hand_pose = np.eye(4)
            hand_pose[:3, :3] = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])
            hand_pose[:3, 3] = (0.3, 0.0, 0.4)
        self.xml = self._mjcf(timestep, np.asarray(hand_pose, dtype=np.float64))
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        name = mujoco.mjtObj
        self.fruit_body = [
            mujoco.mj_name2id(m, name.mjOBJ_BODY, f"fruit{i}") for i in range(len(filled))
        ]
        self.fruit_geom = [
            mujoco.mj_name2id(m, name.mjOBJ_GEOM, f"fruit{i}") for i in range(len(filled))
        ]
        self.fruit_eq = [
            mujoco.mj_name2id(m, name.mjOBJ_EQUALITY, f"pedicel{i}") for i in range(len(filled))
        ]
        self.hand_body = mujoco.mj_name2id(m, name.mjOBJ_BODY, "hand")
        self.pad_geom = [mujoco.mj_name2id(m, name.mjOBJ_GEOM, n) for n in ("pad_l", "pad_r")]
        self.hand_geoms = {mujoco.mj_name2id(m, name.mjOBJ_GEOM, "palm"), *self.pad_geom}
        self.finger_qadr = [
            m.jnt_qposadr[mujoco.mj_name2id(m, name.mjOBJ_JOINT, n)]
            for n in ("finger_l", "finger_r")
        ]
        self.finger_dadr = [
            m.jnt_dofadr[mujoco.mj_name2id(m, name.mjOBJ_JOINT, n)]
            for n in ("finger_l", "finger_r")
        ]
        self.touch_adr = [
            m.sensor_adr[mujoco.mj_name2id(m, name.mjOBJ_SENSOR, n)] for n in ("touch_l", "touch_r")
        ]
        self.fruit_qadr = [m.jnt_qposadr[m.body_jntadr[b]] for b in self.fruit_body]
        n = len(filled)
        self._eq_ids = np.asarray(self.fruit_eq, dtype=np.int64)
        self._quat_idx = np.asarray(self.fruit_qadr, dtype=np.int64)[:, None] + np.arange(3, 7)
        self._rest = self.data.qpos[self._quat_idx].copy()
        self._thr_twist = np.array([f.detach_twist_deg for f in filled], dtype=np.float64)
        self._thr_force = np.array([f.detach_force_n for f in filled], dtype=np.float64)
        self._twist, self._tension = np.zeros(n), np.zeros(n)
        half = self.max_width_m / 2
        self.data.ctrl[:] = half
        self.data.qpos[self.finger_qadr] = half
        self.set_finger_force_limit(sensor_range_n)
        mujoco.mj_forward(self.model, self.data)
        self.step(int(round(settle_s / timestep)))
        self._twist = np.zeros(n)

    # -- model ----------------------------------------------------------------------------------
    def _mjcf(self, dt: float, T: np.ndarray) -> str:
        half = self.max_width_m / 2
        px, py, pz = _PAD_HALF
        fruits, eqs = [], []
        for i, f in enumerate(self.fruits):
            k = PEDICEL_STIFFNESS_N_M * (1 - _PEDICEL_IMP) / (_PEDICEL_IMP * f.mass_kg)
            b = 2.0 * math.sqrt(k)  # critically damped about the rest point
            fruits.append(
                f'<body name="fruit{i}" pos="{_v(f.centre_m)}"><freejoint/>'
                f'<geom name="fruit{i}" type="sphere" size="{f.radius_m:.9g}" '
                f'contype="{_FRUIT}" conaffinity="{_FRUIT | _HAND}" '
                f'mass="{f.mass_kg:.9g}" friction="{f.friction:.9g} 0.005 0.0001" '
                f'rgba="{_v(f.rgba)}"/></body>'
            )
            eqs.append(
                f'<connect name="pedicel{i}" body1="fruit{i}" anchor="0 0 0" '
                f'solref="{-k:.9g} {-b:.9g}" solimp="{_PEDICEL_IMP} {_PEDICEL_IMP} 0.001"/>'
            )
        leaves = [
            f'<geom name="leaf{j}" type="box" size="{_v(lf.half_size_m)}" pos="{_v(lf.centre_m)}" '
            f'quat="{_v(_quat(lf.rotation))}" rgba="0.2 0.6 0.2 1" contype="{_PLANT}" '
            f'conaffinity="{_HAND}"/>'
            for j, lf in enumerate(self.leaves)
        ]
        leaves += [
            f'<geom name="stem{j}" type="capsule" fromto="{_v(st.a_m)} {_v(st.b_m)}" '
            f'size="{st.radius_m:.9g}" rgba="0.2 0.4 0.1 1" contype="{_PLANT}" '
            f'conaffinity="{_HAND}"/>'
            for j, st in enumerate(self.stems)
        ]

        def finger(side: str, sgn: int) -> str:
            return (
                f'<body name="finger_{side}" gravcomp="1">'
                f'<joint name="finger_{side}" type="slide" axis="{sgn} 0 0" range="0 {half:.9g}" '
                f'damping="8" armature="0.01"/>'
                f'<geom name="pad_{side}" type="box" size="{px} {py} {pz}" '
                f'pos="{sgn * px} 0 {_PAD_Z}" mass="0.02" contype="{_HAND}" '
                f'conaffinity="{_FRUIT | _PLANT}"/>'
                f'<site name="pad_{side}" type="box" size="{px + 0.002} {py + 0.001} 0.016" '
                f'pos="{sgn * (px - 0.001)} 0 0"/></body>'
            )

        return f"""<mujoco model="pickpoint_harvest">
  <option timestep="{dt:.9g}" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>
  <default><geom friction="1 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"/></default>
  <worldbody>
    <body name="target" mocap="true" pos="{_v(T[:3, 3])}" quat="{_v(_quat(T[:3, :3]))}"/>
    <body name="hand" pos="{_v(T[:3, 3])}" quat="{_v(_quat(T[:3, :3]))}" gravcomp="1">
      <freejoint/>
      <inertial pos="0 0 -0.06" mass="0.5" diaginertia="0.001 0.001 0.001"/>
      <geom name="palm" type="box" size="{half + 0.01:.9g} {_PALM[1]:.9g} {_PALM[2]:.9g}"
            pos="0 0 {DEFAULT_GRIPPER.palm_z_m:.9g}" contype="{_HAND}"
            conaffinity="{_FRUIT | _PLANT}"/>
      {finger("l", 1)}
      {finger("r", -1)}
    </body>
    {"".join(fruits)}
    {"".join(leaves)}
  </worldbody>
  <contact><exclude body1="finger_l" body2="finger_r"/></contact>
  <equality><weld name="hand" body1="hand" body2="target" solref="0.004 1"
    solimp="0.99 0.999 0.001"/>{"".join(eqs)}</equality>
  <actuator>
    <position name="finger_l" joint="finger_l" kp="3000" forcelimited="true"
              forcerange="-20 20" ctrlrange="0 {half:.9g}"/>
    <position name="finger_r" joint="finger_r" kp="3000" forcelimited="true"
              forcerange="-20 20" ctrlrange="0 {half:.9g}"/>
  </actuator>
  <sensor>
    <touch name="touch_l" site="pad_l" cutoff="{self.sensor_range_n:.9g}"/>
    <touch name="touch_r" site="pad_r" cutoff="{self.sensor_range_n:.9g}"/>
  </sensor>
</mujoco>"""

    # -- state ----------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    def set_finger_force_limit(self, force_n: float) -> None:
        """Cap each finger actuator's force at ``force_n`` newtons (the grip force limit)."""
        self.model.actuator_forcerange[:] = (-float(force_n), float(force_n))

    def hand_pose(self) -> np.ndarray:
        """(4, 4) commanded ``T_base_gripper`` (the mocap target; the hand follows within
        about a millimetre, :meth:`hand_actual`)."""
        T = np.eye(4)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, self.data.mocap_quat[0])
        T[:3, :3], T[:3, 3] = R.reshape(3, 3), self.data.mocap_pos[0]
        return T

    def hand_actual(self) -> np.ndarray:
        """(4, 4) pose of the physical hand body."""
        b = self.hand_body
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.data.xmat[b].reshape(3, 3), self.data.xpos[b]
        return T

    def set_hand_pose(self, T: np.ndarray) -> None:
        self.data.mocap_pos[0] = T[:3, 3]
        self.data.mocap_quat[0] = _quat(T[:3, :3])

    def finger_width(self) -> float:
        """Distance between the pad faces, metres."""
        return float(self.data.qpos[self.finger_qadr].sum())

    def touch(self) -> tuple[float, float]:
        """The (left, right) touch sensor readings, newtons."""
        a = self.touch_adr
        return float(self.data.sensordata[a[0]]), float(self.data.sensordata[a[1]])

    def fruit_attached(self, i: int) -> bool:
        return bool(self.data.eq_active[self.fruit_eq[i]])

    def fruit_pose(self, i: int) -> np.ndarray:
        """(4, 4) pose of fruit ``i`` in the base frame."""
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self.fruit_body[i]].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self.fruit_body[i]]
        return T

    def fruit_of_geom(self, g: int) -> int | None:
        try:
            return self.fruit_geom.index(int(g))
        except ValueError:
            return None

    def pad_contacts(self) -> list[set[int]]:
        """For each pad (left, right), the fruits it touches now."""
        out: list[set[int]] = [set(), set()]
        c = self.data.contact
        for k in range(self.data.ncon):
            g1, g2 = int(c.geom1[k]), int(c.geom2[k])
            for side, pad in enumerate(self.pad_geom):
                other = g2 if g1 == pad else g1 if g2 == pad else None
                fruit = None if other is None else self.fruit_of_geom(other)
                if fruit is not None:
                    out[side].add(fruit)
        return out

    # -- physics --------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps, applying the detachment model after each."""
        for _ in range(int(n)):
            mujoco.mj_step(self.model, self.data)
            self._detach()

    def _detach(self) -> None:
        """The detachment model (module docstring), vectorised over the fruits."""
        d = self.data
        active = d.eq_active[self._eq_ids].astype(bool)
        if not active.any():
            return
        nefc = d.nefc
        rows = d.efc_type[:nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        ids, force = d.efc_id[:nefc][rows], d.efc_force[:nefc][rows]
        sq = np.bincount(ids, weights=force * force, minlength=self.model.neq)
        tension = np.sqrt(sq[self._eq_ids])
        q = d.qpos[self._quat_idx]  # (n, 4) current orientations
        dot = np.abs(np.einsum("ij,ij->i", q, self._rest))  # w of rest^-1 * q, unit quaternions
        twist = np.degrees(2.0 * np.arccos(np.minimum(1.0, dot)))
        self._twist = np.where(active, np.maximum(self._twist, twist), self._twist)
        self._tension = np.where(active, tension, self._tension)
        off = active & (self._twist > self._thr_twist) & (self._tension > self._thr_force)
        for i in np.flatnonzero(off):
            d.eq_active[self.fruit_eq[i]] = 0

    @property
    def max_twist_deg(self) -> list[float]:
        """Per fruit, the largest twist from its rest orientation so far, degrees."""
        return [float(v) for v in self._twist]

    @property
    def tension_n(self) -> list[float]:
        """Per fruit, the pedicel tension at the last step (the last while attached), newtons."""
        return [float(v) for v in self._tension]
