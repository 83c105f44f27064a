"""dm_control tasks for the tilting robot: ``stand``, ``stepover`` and ``walk``.

Built like ``dm_control/suite/walker.py``: module constants, a :class:`Physics` subclass whose
accessors carry the paper's names (``beta``, ``foot_angle``, ``contact_mode``, ``zmp``,
``com``, ``support``, ``security_bounds``), one :class:`base.Task` per behaviour and a
:func:`load` that returns a ``dm_control.rl.control.Environment``::

    from tiltbot_mj.apps import env
    e = env.load("walk", task_kwargs={"time_limit": 2.0, "random": 0})
    ts = e.reset()
    ts = e.step(np.zeros(5))          # torques on beta1..beta5, N m

Frames (docs/conventions.md): world x horizontal (the paper's xi), z up (the paper's eta); planar
points are ``(x, z)``; angles are counter-clockwise positive about (0, -1, 0).

Actions: the five joint torques ``tau`` (N m) on ``beta1..beta5``, bounded to
``[-torque_limit, torque_limit]`` (the model's motors are unbounded; the task clips). One action
is held for ``CONTROL_TIMESTEP`` (several 1 ms physics steps).

Observations (all float64):

================  =====  ============================================================
``beta``          (5,)   joint angles beta1..beta5, rad
``beta_dot``      (5,)   their velocities, rad/s
``foot_angle``    (2,)   angle of the reference and the opposite foot to the ground,
                         wrapped to [-pi, pi) (0: sole flat and facing down), rad
``foot_angle_dot`` (2,)  their angular velocities, rad/s
``com``           (2,)   height of the centre of mass above the ground (m) and its horizontal
                         velocity (m/s)
``contact_mode``  (8,)   one-hot of z = 0..6; index 7 is double support (both feet touch)
``zmp``           (2,)   ZMP relative to the stance foot: (zmp - x_c) / (l_f / 2) with x_c the
                         world x of the stance foot's sole centre (+-1 at its edges), and a
                         flag 1.0 when the ZMP is defined (one foot touches), else (0, 0)
================  =====  ============================================================

Modelling assumptions of the tasks (each also noted where it is used):
- an episode starts from the straight chain standing on the reference foot (all beta = 0,
  the singular configuration of the stepover) with the sole flat on the ground, plus a
  Gaussian perturbation of beta (std ``init_noise``) drawn from the task's random state;
- a fall is a contact of a link or of a foot's top face with the floor
  (``ContactState.ground_contact``); ``stand`` and ``walk`` end the episode there
  (discount 0), ``stepover`` too;
- the ZMP is the project's measured ZMP (``tiltbot_mj.zmp``, from ``cfrc_ext``); it is
  defined only while exactly one foot touches the floor.
"""

from __future__ import annotations

import collections
import math

import mujoco as _mujoco
import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import containers
from dm_env import specs

from tiltbot_mj.contact.classifier import ContactClassifier, ContactState
from tiltbot_mj.contact.zmp import ZmpMeter
from tiltbot_mj.model import paths
from tiltbot_mj.model.mjcf import EDGE_SITES, NU

_DEFAULT_TIME_LIMIT = {"stand": 5.0, "stepover": 3.0, "walk": 10.0}  # s
CONTROL_TIMESTEP = 0.005  # s: five 1 ms physics steps per action

# Bound of each joint torque, N m. Assumption (the paper gives no motor data): about 1.2x the
# ankle torque that holds the whole chain stretched out horizontally over one foot.
TORQUE_LIMIT = 5.0

INIT_NOISE = 0.02  # rad, std of the perturbation of beta at the start of an episode
# Start height eta of the reference sole, m: the static penetration of the standing robot in
# the model's soft contact (the straight chain settles there), so that the foot carries its
# weight from the first step (at eta = 0 the contacts exist but carry no force: z = 0).
_INIT_ETA = -1.2e-5

# Security margin of the ZMP inside the support interval, m (the controller's default).
ZMP_MARGIN = 0.02

# Stand: height of the centre of mass above which "standing" is fully rewarded, m. The
# straight chain has its centre of mass 0.417 m above the sole.
_STAND_HEIGHT = 0.38
# Walk: forward speed of the centre of mass for full reward, m/s, and the height below which
# the body counts as collapsed, m.
_WALK_SPEED = 0.1
_WALK_HEIGHT = 0.15
# Stepover: the opposite foot counts as down when its sole centre is this close to the floor, m.
_SOLE_DOWN = 0.005

N_MODES = 8  # z = 0..6 and double support
DOUBLE_SUPPORT_INDEX = 7

SUITE = containers.TaggedTasks()


def get_model_and_assets() -> tuple[str, dict]:
    """The package's MJCF (``tiltbot_mj.paths.default_model_path()``) and its assets (none)."""
    return paths.default_model_path().read_text(), {}


_UNREAD = object()


def _wrap(angle: float) -> float:
    """``angle`` wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


class Physics(mujoco.Physics):
    """Physics of the tilting robot with accessors named after the paper.

    Derived quantities (positions of edges and of the centre of mass, ``contact_state``,
    ``contact_mode``, ``zmp``, ``com_velocity``) are computed from a forward pass
    (``mj_forward``, then ``mj_subtreeVel`` and ``mj_rnePostConstraint``)
    at the current ``qpos``, ``qvel`` and ``ctrl``; it is rerun only when these change, and
    each derived quantity is read once per forward pass (an accessor returns a copy). It
    writes derived fields only (accelerations, contact forces), never the state, so calling an
    accessor does not change the simulation.
    """

    # --------------------------------------------------------------------- internal helpers

    # Every dm_control entry point that rewrites mjData invalidates the cached forward pass
    # (a reset zeroes cfrc_ext even when the state comes out equal to the cached one).
    def reset(self, *args, **kwargs):
        self._synced_key = None
        return super().reset(*args, **kwargs)

    def after_reset(self):
        self._synced_key = None
        return super().after_reset()

    def forward(self):
        self._synced_key = None
        return super().forward()

    def step(self, *args, **kwargs):
        self._synced_key = None
        return super().step(*args, **kwargs)

    def _sync(self) -> None:
        """Make contact forces and velocities of ``data`` consistent with the current state."""
        d = self.data.ptr
        key = (d.time, d.qpos.tobytes(), d.qvel.tobytes(), d.ctrl.tobytes())
        if getattr(self, "_synced_key", None) == key and getattr(self, "_synced_data", None) is d:
            return
        m = self.model.ptr
        _mujoco.mj_forward(m, d)
        _mujoco.mj_subtreeVel(m, d)
        _mujoco.mj_rnePostConstraint(m, d)  # cfrc_ext, for the measured ZMP
        self._synced_key = key
        self._synced_data = d
        self._synced_state = None  # the contact state of this forward pass, when asked for
        self._derived = {}  # the other quantities read from this forward pass, by name

    def _read(self, name: str, read):
        """``read()`` of the current forward pass, computed once per pass (``_sync``)."""
        self._sync()
        value = self._derived.get(name, _UNREAD)
        if value is _UNREAD:
            self._classifier()
            value = self._derived[name] = read(self.data.ptr)
        return value

    def _classifier(self) -> ContactClassifier:
        m = self.model.ptr
        c = getattr(self, "_contact_classifier", None)
        if c is None or c.model is not m:
            c = ContactClassifier(m)
            self._contact_classifier = c
            self._zmp_meter = ZmpMeter(m, classifier=c)
            ids = [m.site(n).id for n in EDGE_SITES]
            self._edge_ids = np.array(ids)
            self._foot_ids = np.array([m.body("foot_ref").id, m.body("foot_opp").id])
            self._root = int(m.body("foot_ref").id)
        return c

    # --------------------------------------------------------------------- coordinates

    def q(self) -> np.ndarray:
        """Generalized coordinates ``(xi, eta, alpha, beta1..beta5)``, shape (8,)."""
        return self.data.qpos[:8].copy()

    def q_dot(self) -> np.ndarray:
        """Generalized velocities, shape (8,)."""
        return self.data.qvel[:8].copy()

    def beta(self) -> np.ndarray:
        """Joint angles ``beta1..beta5``, rad, shape (5,)."""
        return self.data.qpos[3:8].copy()

    def beta_dot(self) -> np.ndarray:
        """Joint velocities ``beta1_dot..beta5_dot``, rad/s, shape (5,)."""
        return self.data.qvel[3:8].copy()

    def foot_angle(self, foot: str = "ref") -> float:
        """Angle of a foot to the ground, rad, wrapped to [-pi, pi); 0: sole flat, facing down.

        ``"ref"``: alpha (``qpos[2]``). ``"opp"``: phi = alpha + beta1 + ... + beta5 + pi (the
        opposite foot's frame is turned by pi relative to link 4, docs/conventions.md).
        """
        qpos = self.data.qpos
        if foot == "ref":
            return _wrap(float(qpos[2]))
        if foot == "opp":
            return _wrap(float(qpos[2]) + sum(qpos[3:8].tolist()) + math.pi)
        raise ValueError(f"foot must be 'ref' or 'opp', got {foot!r}")

    def foot_angles(self) -> np.ndarray:
        """``(foot_angle("ref"), foot_angle("opp"))``, rad, shape (2,)."""
        alpha, *beta = self.data.qpos[2:8].tolist()
        return np.array([_wrap(alpha), _wrap(alpha + sum(beta) + math.pi)])

    def foot_angle_dots(self) -> np.ndarray:
        """Angular velocities of the reference and the opposite foot, rad/s, shape (2,)."""
        alpha_dot, *beta_dot = self.data.qvel[2:8].tolist()
        return np.array([alpha_dot, alpha_dot + sum(beta_dot)])

    def edges(self) -> np.ndarray:
        """World (x, z) of the sole edges ``ref_edge_neg, ref_edge_pos, opp_edge_neg,
        opp_edge_pos``, m, shape (4, 2)."""
        return self._read("edges", lambda d: d.site_xpos[self._edge_ids, ::2]).copy()

    def sole_centre(self, foot: str = "ref") -> np.ndarray:
        """World (x, z) of a foot's sole centre (its body origin), m, shape (2,)."""
        self._classifier()
        if foot not in ("ref", "opp"):
            raise ValueError(f"foot must be 'ref' or 'opp', got {foot!r}")
        b = self._foot_ids[0 if foot == "ref" else 1]
        return self._read(foot + "_sole", lambda d: d.xpos[b, ::2].copy()).copy()

    # --------------------------------------------------------------------- centre of mass

    def com(self) -> np.ndarray:
        """World (x, z) of the robot's centre of mass, m, shape (2,)."""
        return self._read("com", lambda d: d.subtree_com[self._root, ::2].copy()).copy()

    def com_velocity(self) -> np.ndarray:
        """World (x, z) velocity of the robot's centre of mass, m/s, shape (2,)."""
        return self._read("com_velocity", lambda d: d.subtree_linvel[self._root, ::2].copy()).copy()

    # --------------------------------------------------------------------- contact and ZMP

    def contact_state(self) -> ContactState:
        """Both feet's states and the mode z (:class:`tiltbot_mj.contact.ContactState`)."""
        self._sync()
        state = self._synced_state
        if state is None:  # classified once per forward pass (the classifier has no state)
            state = self._synced_state = self._classifier().classify(self.data.ptr)
        return state

    def contact_mode(self) -> int | None:
        """The paper's mode z in 0..6, ``None`` for double support (both feet touch)."""
        return self.contact_state().z

    def fallen(self) -> bool:
        """A link or a foot's top face touches the floor (the robot has fallen)."""
        return self.contact_state().ground_contact

    def support(self) -> np.ndarray | None:
        """Support interval ``[x_left, x_right]`` (world x, m, shape (2,)) of the foot in
        stable contact (z = 2 or 5); ``None`` in any other mode."""
        z = self.contact_mode()
        if z not in (2, 5):
            return None
        e = self.edges()
        pair = e[0:2, 0] if z == 2 else e[2:4, 0]
        return np.sort(pair)

    def security_bounds(self, margin: float = ZMP_MARGIN) -> np.ndarray | None:
        """The security subset ``[b_lower, b_upper]`` = support shrunk by ``margin`` (m) on
        both sides, world x, shape (2,); ``None`` without stable contact."""
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0, got {margin}")
        s = self.support()
        if s is None:
            return None
        if 2 * margin >= s[1] - s[0]:
            raise ValueError(
                f"margin {margin} m leaves no security subset of the "
                f"{s[1] - s[0]:.3f} m support; use a smaller margin"
            )
        return np.array([s[0] + margin, s[1] - margin])

    def zmp(self) -> float | None:
        """The measured ZMP, world x (m), while exactly one foot touches the floor; else ``None``.

        :class:`tiltbot_mj.zmp.ZmpMeter`: from ``cfrc_ext`` of the stance foot (filled by
        ``mj_rnePostConstraint`` in the forward pass), the point of the ground line about which
        the contact wrench has no moment.
        """
        state = self.contact_state()
        return self._read("zmp", lambda d: self._zmp_meter.measure(d, state))

    def center_of_pressure(self) -> float | None:
        """Centre of pressure of the stance foot's floor contacts, world x (m); else ``None``.

        ``sum_i f_n,i x_i / sum_i f_n,i`` over the stance foot's loaded contacts, from the
        contact normal forces. Assumption: the floor is the plane z = 0, so the tangential
        forces act in it and add no moment about the ground line (up to the sub-millimetre
        penetration). An independent route to the ZMP of a foot on flat ground.
        """
        state = self.contact_state()
        if state.stance is None:
            return None
        c = self._classifier()
        d = self.data.ptr
        n = d.ncon
        geom = d.contact.geom[:n]
        other = np.where(geom[:, 0] == c.floor, geom[:, 1], geom[:, 0])
        on_floor = (geom[:, 0] == c.floor) | (geom[:, 1] == c.floor)
        foot = c.foot_geoms[0 if state.stance == "ref" else 1]
        fn = c.normal_forces(d)
        sel = on_floor & (other == foot) & (fn > 0)
        total = float(np.sum(fn[sel]))
        if total <= 0:
            return None
        return float(np.sum(fn[sel] * d.contact.pos[:n, 0][sel]) / total)


# ------------------------------------------------------------------------------- tasks


class _TiltbotTask(base.Task):
    """Shared parts: start pose, bounded torque actions, observations, fall termination."""

    def __init__(
        self, torque_limit: float = TORQUE_LIMIT, init_noise: float = INIT_NOISE, random=None
    ):
        """Args:
        torque_limit: bound of each joint torque, N m (> 0).
        init_noise: std of the Gaussian perturbation of beta at reset, rad (>= 0).
        random: ``numpy.random.RandomState``, an integer seed, or None.
        """
        if not (math.isfinite(torque_limit) and torque_limit > 0):
            raise ValueError(f"torque_limit must be a finite number > 0, got {torque_limit}")
        if not (math.isfinite(init_noise) and init_noise >= 0):
            raise ValueError(f"init_noise must be a finite number >= 0, got {init_noise}")
        self._torque_limit = float(torque_limit)
        self._init_noise = float(init_noise)
        super().__init__(random=random)

    def action_spec(self, physics):
        """Five joint torques on beta1..beta5, N m, each in [-torque_limit, torque_limit]."""
        lim = np.full(NU, self._torque_limit)
        return specs.BoundedArray(shape=(NU,), dtype=float, minimum=-lim, maximum=lim, name="tau")

    def before_step(self, action, physics):
        """Apply the clipped torques; raises ValueError for a wrong shape or non-finite action."""
        a = np.asarray(action, dtype=float)
        if a.shape != (NU,):
            raise ValueError(
                f"action must have shape (5,) (torques on beta1..beta5), got {a.shape}"
            )
        # a @ a is finite only if every entry is (if not, it may still overflow: ask again)
        if not math.isfinite(float(a @ a)) and not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {a}; replace nan/inf by torques")
        lim = self._torque_limit
        np.minimum(np.maximum(a, -lim), lim, out=physics.data.ctrl)  # np.clip, 1 us faster

    def initialize_episode(self, physics):
        """Straight chain on the reference foot, sole flat on the ground (assumption: the
        stepover's singular configuration), beta perturbed by ``init_noise``."""
        physics.data.qpos[:] = 0.0
        physics.data.qvel[:] = 0.0
        physics.data.qpos[1] = _INIT_ETA
        physics.data.qpos[3:8] = self._init_noise * self.random.randn(NU)
        super().initialize_episode(physics)

    def get_observation(self, physics):
        """See the module docstring for names, shapes and units."""
        state = physics.contact_state()
        obs = collections.OrderedDict()
        obs["beta"] = physics.beta()
        obs["beta_dot"] = physics.beta_dot()
        obs["foot_angle"] = physics.foot_angles()
        obs["foot_angle_dot"] = physics.foot_angle_dots()
        obs["com"] = np.array([physics.com()[1], physics.com_velocity()[0]])
        mode = np.zeros(N_MODES)
        mode[DOUBLE_SUPPORT_INDEX if state.z is None else state.z] = 1.0
        obs["contact_mode"] = mode
        obs["zmp"] = _zmp_observation(physics, state)
        return obs

    def get_termination(self, physics):
        """Discount 0 (episode over) on a fall; ``None`` otherwise."""
        if physics.fallen():
            return 0.0
        return None


def _tolerance(x, bounds, margin, sigmoid="gaussian", value_at_margin=0.1) -> float:
    """``dm_control.utils.rewards.tolerance`` for a scalar ``x``, margin > 0 and the
    ``gaussian`` or ``linear`` sigmoid, in plain float arithmetic (a reward is a few such
    terms per step; dm_control's array version costs about 20 us a call). The tests hold it to
    dm_control's."""
    lower, upper = bounds
    if lower <= x <= upper:
        return 1.0
    d = ((lower - x) if x < lower else (x - upper)) / margin
    if sigmoid == "gaussian":
        scale = math.sqrt(-2.0 * math.log(value_at_margin))
        return math.exp(-0.5 * (d * scale) ** 2)
    scaled = d * (1.0 - value_at_margin)  # linear
    return 1.0 - scaled if abs(scaled) < 1 else 0.0


def _zmp_observation(physics: Physics, state: ContactState) -> np.ndarray:
    """``[(zmp - x_c) / (l_f / 2), 1]`` for stance foot centre x_c, or ``[0, 0]``; shape (2,)."""
    zmp = physics.zmp()
    if zmp is None:
        return np.zeros(2)
    e = physics.edges()
    pair = e[0:2, 0] if state.stance == "ref" else e[2:4, 0]
    centre = 0.5 * (float(pair[0]) + float(pair[1]))
    half = 0.5 * math.hypot(float(e[1, 0] - e[0, 0]), float(e[1, 1] - e[0, 1]))
    return np.array([(zmp - centre) / half, 1.0])


def _zmp_inside(physics: Physics, margin: float) -> float:
    """1 when the ZMP lies in [b_lower, b_upper], decaying to 0.1 at the support's edges;
    0 without stable contact."""
    bounds = physics.security_bounds(margin)
    zmp = physics.zmp()
    if bounds is None or zmp is None:
        return 0.0
    return _tolerance(float(zmp), (float(bounds[0]), float(bounds[1])), max(margin, 1e-3))


class Stand(_TiltbotTask):
    """Keep standing on one foot: the centre of mass high and the ZMP inside [b_lower, b_upper].

    reward = standing * (1 + 3 * zmp_inside) / 4, with ``standing`` = tolerance of the centre
    of mass height (1 above ``_STAND_HEIGHT``) and ``zmp_inside`` = tolerance of the ZMP in the
    security subset (0 without stable contact).
    """

    def __init__(self, margin: float = ZMP_MARGIN, **kwargs):
        if not (math.isfinite(margin) and 0 <= margin < 0.1):
            raise ValueError(f"margin must be a number in [0, 0.1) m (half the foot), got {margin}")
        self._margin = float(margin)
        super().__init__(**kwargs)

    def get_reward(self, physics):
        if physics.fallen():
            return 0.0
        standing = _tolerance(
            physics.com()[1], bounds=(_STAND_HEIGHT, float("inf")), margin=_STAND_HEIGHT / 2
        )
        return float(standing * (1 + 3 * _zmp_inside(physics, self._margin)) / 4)


class Stepover(_TiltbotTask):
    """Swing the opposite foot over the reference foot and put it down flat (z = 5).

    reward = down * flat, with ``down`` = tolerance of the opposite sole centre's height
    (1 below ``_SOLE_DOWN``) and ``flat`` = tolerance of its foot angle around 0; 0 after a fall.
    """

    def get_reward(self, physics):
        if physics.fallen():
            return 0.0
        height = physics.sole_centre("opp")[1]
        down = _tolerance(
            height,
            bounds=(-float("inf"), _SOLE_DOWN),
            margin=0.8,
            sigmoid="linear",
            value_at_margin=0.0,
        )
        flat = _tolerance(physics.foot_angle("opp"), bounds=(-0.05, 0.05), margin=math.pi / 2)
        return float(down * flat)


class Walk(_TiltbotTask):
    """Move the centre of mass forward (+x) without falling.

    reward = upright * (5 * move + 1) / 6 (as in the suite's walker), with ``move`` = linear
    tolerance of the forward speed of the centre of mass (1 above ``_WALK_SPEED``) and
    ``upright`` = tolerance of its height (1 above ``_WALK_HEIGHT``).
    """

    def __init__(self, speed: float = _WALK_SPEED, **kwargs):
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a finite number > 0 (m/s), got {speed}")
        self._speed = float(speed)
        super().__init__(**kwargs)

    def get_reward(self, physics):
        if physics.fallen():
            return 0.0
        upright = _tolerance(
            physics.com()[1], bounds=(_WALK_HEIGHT, float("inf")), margin=_WALK_HEIGHT
        )
        move = _tolerance(
            physics.com_velocity()[0],
            bounds=(self._speed, float("inf")),
            margin=self._speed,
            value_at_margin=0.5,
            sigmoid="linear",
        )
        return float(upright * (5 * move + 1) / 6)


_TASKS = {"stand": Stand, "stepover": Stepover, "walk": Walk}


def _make(name: str, time_limit=None, random=None, environment_kwargs=None, **task_kwargs):
    physics = Physics.from_xml_string(*get_model_and_assets())
    task = _TASKS[name](random=random, **task_kwargs)
    limit = _DEFAULT_TIME_LIMIT[name] if time_limit is None else float(time_limit)
    if not limit > 0:
        raise ValueError(f"time_limit must be > 0 s, got {time_limit}")
    kw = dict(environment_kwargs or {})
    kw.setdefault("control_timestep", CONTROL_TIMESTEP)
    return control.Environment(physics, task, time_limit=limit, **kw)


@SUITE.add("tiltbot")
def stand(time_limit=None, random=None, environment_kwargs=None, **task_kwargs):
    """The Stand task (default time limit 5 s)."""
    return _make("stand", time_limit, random, environment_kwargs, **task_kwargs)


@SUITE.add("tiltbot")
def stepover(time_limit=None, random=None, environment_kwargs=None, **task_kwargs):
    """The Stepover task (default time limit 3 s)."""
    return _make("stepover", time_limit, random, environment_kwargs, **task_kwargs)


@SUITE.add("tiltbot")
def walk(time_limit=None, random=None, environment_kwargs=None, **task_kwargs):
    """The Walk task (default time limit 10 s)."""
    return _make("walk", time_limit, random, environment_kwargs, **task_kwargs)


TASK_NAMES = tuple(_TASKS)


def load(
    task_name: str, task_kwargs: dict | None = None, environment_kwargs: dict | None = None
) -> control.Environment:
    """A ``dm_control.rl.control.Environment`` of task ``"stand"``, ``"stepover"`` or ``"walk"``.

    Args:
      task_name: one of :data:`TASK_NAMES`.
      task_kwargs: ``time_limit`` (s), ``random`` (seed or RandomState), ``torque_limit``
        (N m), ``init_noise`` (rad), and per task ``margin`` (stand, m) or ``speed`` (walk, m/s).
      environment_kwargs: passed to ``control.Environment`` (e.g. ``flat_observation``,
        ``control_timestep``).
    """
    if task_name not in _TASKS:
        raise ValueError(f"unknown task {task_name!r}; choose one of {', '.join(_TASKS)}")
    if task_kwargs is not None and not isinstance(task_kwargs, dict):
        raise TypeError(f"task_kwargs must be a dict, got {type(task_kwargs).__name__}")
    return SUITE[task_name](environment_kwargs=environment_kwargs, **(task_kwargs or {}))
