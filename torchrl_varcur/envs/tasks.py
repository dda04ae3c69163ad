"""PandaReach and PandaPush as ``dm_control.suite.base.Task`` subclasses (panda-gym semantics).

As in panda-gym 2.0.4, which the thesis used, an episode never ends on success (v3 ends it):
it is truncated after ``EPISODE_STEPS``.

Every quantity is computed by a vectorised method over ``[N, ...]`` arrays gathered from
``N`` MuJoCo datas; the dm_control ``Task`` interface calls them with ``N = 1`` and the
batched TorchRL env (:mod:`torchrl_varcur.envs.batched`) with all its copies, so the two
run the same task code.
"""

from __future__ import annotations

import collections
import logging
import math

import numpy as np
from dm_control import mjcf
from dm_control.mjcf import physics as mjcf_physics
from dm_control.mujoco import engine, index, wrapper
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs
from scipy.spatial.transform import Rotation

from torchrl_varcur.envs.constants import (  # noqa: F401 (DECOY_DEFAULTS: the task's own table)
    DECOY_DEFAULTS,
    DECOY_DELTA,
    DECOY_DELTA_SPARSE,
    DECOY_DISTANCE,
    DECOY_GOAL_DISTANCE,
    DECOY_MIN_ANGLE,
    DECOY_WORKSPACE,
    DISTANCE_THRESHOLD,
    GOAL_RANGE,
    OBJECT_RANGE,
)
from torchrl_varcur.envs.controller import DifferentialIK
from torchrl_varcur.envs.panda_model import (
    CUBE_HALF_SIZE,
    DECOY_SENSORS,
    NEUTRAL_QPOS,
    PHYSICS_TIMESTEP,
    PUSH_SENSORS,
    REACH_SENSORS,
    Layout,
)

log = logging.getLogger(__name__)

# The tasks' numbers (panda-gym's), in one place.
EPISODE_STEPS = 50  # episodes end by truncation after 50 control steps
N_SUB_STEPS = 20  # 25 Hz control: 20 substeps of 2 ms
CONTROL_TIMESTEP = N_SUB_STEPS * PHYSICS_TIMESTEP
ACTION_SCALE = 0.05  # an action is an end-effector displacement of at most 5 cm per step
REWARD_TYPES = ("dense", "sparse")
# PandaReachDecoy (spec section 11): a decoy near the start, the goal far on the other side.
START_TCP = (0.038440, 0.0, 0.199000)  # the TCP at the neutral pose (a test holds it to MuJoCo)


def contact_sensor_address(model) -> int | None:
    """``sensordata`` index of the Push scene's ``hand_cube_contacts`` sensor (None elsewhere)."""
    import mujoco

    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "hand_cube_contacts")
    return None if i < 0 else int(model.sensor_adr[i])


def step_holding_contacts(model, data, nstep: int, address: int | None) -> None:
    """dm_control's legacy physics step (``mj_step2``, ``nstep - 1`` x ``mj_step``,
    ``mj_step1``), the same arithmetic, with the contact sensor at ``address`` left holding
    its largest value over the states the step passed through (each substep's and the
    last), not only the last state's: a touch inside one control step is not missed."""
    import mujoco

    mujoco.mj_step2(model, data)
    if address is None:
        if nstep > 1:
            mujoco.mj_step(model, data, nstep - 1)
        mujoco.mj_step1(model, data)
        return
    # One view of sensordata for the whole step: ``data.sensordata`` makes a new ndarray view
    # (of the same buffer) at each access; at every substep that is about 6-7 % of Push's
    # physics by the medians, a difference not resolved on our VM (packing README).
    sensordata, step, most = data.sensordata, mujoco.mj_step, 0.0
    for _ in range(nstep - 1):
        step(model, data)  # its forward pass sensed this substep's state
        most = max(most, sensordata[address])
    mujoco.mj_step1(model, data)
    sensordata[address] = max(most, sensordata[address])


class PandaPhysics(mjcf.Physics):
    """Physics of the Panda scenes. The tasks read many copies at once, as ``[N, k]``
    arrays of ``sensordata`` named by the scene's :class:`Layout` (``REACH_SENSORS``,
    ``PUSH_SENSORS``, ``DECOY_SENSORS``), rather than through per-copy accessors.

    A step is dm_control's, except that Push's contact sensor holds the largest number of
    hand-cube contacts over the step's substeps (:func:`step_holding_contacts`)."""

    def _reload_from_data(self, data) -> None:
        # dm_control's ``engine.Physics._reload_from_data`` and ``mjcf.Physics``'s, less the
        # named indexers (``physics.named``), which are built on first use instead
        # (:attr:`named`): nothing in a step or a reset reads them, and building them was
        # about 10 ms of a copy's 12 ms here (160 copies of the decoy task: 1.98 s -> 0.39 s;
        # a 5-seed ``fast`` pack, its evaluation env and a template hold 241).
        if not isinstance(data, wrapper.MjData):
            raise TypeError(f"Expected wrapper.MjData. Got: {type(data)}.")
        self._data = data
        self._warnings = self.data.warning.number
        self._warnings_before = np.empty_like(self._warnings)
        self._new_warnings = np.empty(dtype=bool, shape=(len(self._warnings),))
        with self._contexts_lock:
            if self._contexts:
                self._free_rendering_contexts()
        try:
            self.after_reset()
        except control.PhysicsError as err:
            log.warning(err)
        self._named = None
        self._bindings = {(): mjcf_physics._EMPTY_BINDING}
        self._dirty = False

    @property
    def named(self) -> engine.NamedIndexStructs:
        """dm_control's named indexing of the model and data, built on first use."""
        if self._named is None:
            axes = index.make_axis_indexers(self.model)
            self._named = engine.NamedIndexStructs(
                model=index.struct_indexer(self.model, "mjmodel", axes),
                data=index.struct_indexer(self.data, "mjdata", axes),
            )
        return self._named

    def _step_with_up_to_date_position_velocity(self, nstep: int = 1) -> None:
        import mujoco

        if self.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4.value:
            return super()._step_with_up_to_date_position_velocity(nstep)  # dm_control's
        step_holding_contacts(
            self.model.ptr, self.data.ptr, nstep, contact_sensor_address(self.model.ptr)
        )


class PandaReach(base.Task):
    """Move the tool centre point to a goal drawn uniformly in a 0.3 m cube above the table.

    Reward: ``dense`` = ``-d``, ``sparse`` = ``-(d > 0.05)``, with ``d`` the distance from the
    achieved to the desired goal; ``success`` = ``d < 0.05``. Episodes never terminate; the
    environment's time limit truncates them.
    """

    with_cube = False
    with_decoy = False
    sensors = REACH_SENSORS
    #: The ``observation`` entry, by name.
    observation_layout = Layout(("tcp_pos", 3), ("tcp_linvel", 3))
    #: Boolean per-step entries of :meth:`observe` (``[N, 1]``).
    flags = ("success",)

    def __init__(
        self,
        reward_type: str = "dense",
        distance_threshold: float = DISTANCE_THRESHOLD,
        goal_range: float = GOAL_RANGE,
        random=None,
    ):
        if reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {reward_type!r}")
        if not distance_threshold > 0 or not goal_range >= 0:
            raise ValueError("distance_threshold must be > 0 and goal_range >= 0")
        super().__init__(random=random)
        self.reward_type = reward_type
        self.distance_threshold = distance_threshold
        self.goal_range = goal_range
        self._controller = None
        self.control_timestep = CONTROL_TIMESTEP

    # ---- dm_control Task interface (N = 1) -------------------------------------------
    def action_spec(self, physics):
        """End-effector displacement in [-1, 1]^3 (times 5 cm)."""
        return specs.BoundedArray((3,), np.float64, -1.0, 1.0, name="action")

    def initialize_episode(self, physics):
        """Arm to panda-gym's neutral pose; goal (and cube) drawn from ``self.random``."""
        self.reset_episode(physics, self.random)

    def before_step(self, action, physics):
        """Differential IK from the displacement to the arm's joint position targets."""
        action = check_action(np.asarray(action, dtype=np.float64)[None], 1)
        physics.data.ctrl[:7] = self.controller(physics.model.ptr).joint_targets(
            action, [physics.data.ptr]
        )[0]

    def get_observation(self, physics):
        """``observation``, ``achieved_goal``, ``desired_goal`` and the task's flags (as 0./1.)."""
        obs = self.observe(*gather([physics]))
        return collections.OrderedDict((k, v[0].astype(np.float64)) for k, v in obs.items())

    def get_reward(self, physics):
        """The task's reward (:meth:`reward_of` its observation)."""
        return float(self.reward_of(self.observe(*gather([physics])))[0])

    # ---- vectorised task logic, shared with the batched env ---------------------------
    def controller(self, model) -> DifferentialIK:
        """The IK controller for ``model`` (built once)."""
        if self._controller is None or self._controller.model is not model:
            self._controller = DifferentialIK(
                model, control_timestep=self.control_timestep, max_displacement=ACTION_SCALE
            )
        return self._controller

    def reset_episode(self, physics, random: np.random.RandomState) -> None:
        """Neutral arm, goal drawn uniformly in the goal range; call inside ``reset_context``."""
        physics.data.qpos[:7] = NEUTRAL_QPOS
        physics.data.ctrl[:7] = NEUTRAL_QPOS
        physics.data.mocap_pos[0] = self.sample_goal(random)

    def sample_goal(self, random: np.random.RandomState) -> np.ndarray:
        """Uniform in ``[-r/2, r/2]^2 x [0, r]`` (panda-gym's Reach goal range)."""
        half = self.goal_range / 2
        return random.uniform([-half, -half, 0.0], [half, half, self.goal_range])

    def achieved_goal(self, sensordata: np.ndarray) -> np.ndarray:
        """Tool centre point position ``[N, 3]``."""
        return sensordata[:, self.sensors["tcp_pos"]]

    def observation(self, sensordata: np.ndarray) -> np.ndarray:
        """TCP position and linear velocity ``[N, 6]`` (:attr:`observation_layout`)."""
        s = self.sensors
        return np.concatenate([sensordata[:, s["tcp_pos"]], sensordata[:, s["tcp_linvel"]]], 1)

    def distance(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """Euclidean distance ``[N]``."""
        return np.linalg.norm(achieved - desired, axis=-1)

    def reward(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """``-d`` or ``-(d > threshold)``, ``[N]``."""
        d = self.distance(achieved, desired)
        if self.reward_type == "sparse":
            return -(d > self.distance_threshold).astype(np.float64)
        return -d

    def reward_of(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The reward ``[N]`` of the state :meth:`observe` described."""
        return self.reward(obs["achieved_goal"], obs["desired_goal"])

    def observe(self, sensordata: np.ndarray, goal: np.ndarray) -> dict[str, np.ndarray]:
        """All observation entries for ``N`` copies."""
        achieved = self.achieved_goal(sensordata)
        return {
            "observation": self.observation(sensordata),
            "achieved_goal": achieved,
            "desired_goal": goal,
            "success": (self.distance(achieved, goal) < self.distance_threshold)[:, None],
        }


class PandaPush(PandaReach):
    """Push a 4 cm cube, by contact only, to a goal on the table (panda-gym's PandaPush).

    Cube start and goal are uniform in 0.3 m squares centred on the origin; the achieved
    goal is the cube position; the fingers stay closed.
    """

    with_cube = True
    sensors = PUSH_SENSORS
    observation_layout = PandaReach.observation_layout + Layout(
        ("cube_pos", 3), ("cube_euler", 3), ("cube_linvel", 3), ("cube_angvel", 3)
    )

    def __init__(self, *args, object_range: float = OBJECT_RANGE, **kwargs):
        super().__init__(*args, **kwargs)
        if not object_range >= 0:
            raise ValueError("object_range must be >= 0")
        self.object_range = object_range

    def reset_episode(self, physics, random: np.random.RandomState) -> None:
        """Neutral arm, goal then cube start drawn in their squares, cube at rest."""
        super().reset_episode(physics, random)
        half = self.object_range / 2
        cube_xy = random.uniform([-half, -half], [half, half])
        physics.data.qpos[7:14] = [*cube_xy, CUBE_HALF_SIZE, 1.0, 0.0, 0.0, 0.0]

    def sample_goal(self, random: np.random.RandomState) -> np.ndarray:
        """Uniform on the table in ``[-r/2, r/2]^2``, at the cube's resting height."""
        half = self.goal_range / 2
        xy = random.uniform([-half, -half], [half, half])
        return np.array([*xy, CUBE_HALF_SIZE])

    def achieved_goal(self, sensordata: np.ndarray) -> np.ndarray:
        """Cube position ``[N, 3]``."""
        return sensordata[:, self.sensors["cube_pos"]]

    flags = ("success", "touching")

    def observe(self, sensordata: np.ndarray, goal: np.ndarray) -> dict[str, np.ndarray]:
        """Reach's entries plus ``touching``: the hand or a finger touched the cube during the
        control step (MuJoCo's contact sensor, at any of the step's substeps)."""
        obs = super().observe(sensordata, goal)
        obs["touching"] = sensordata[:, self.sensors["hand_cube_contacts"]] > 0
        return obs

    def observation(self, sensordata: np.ndarray) -> np.ndarray:
        """TCP position, velocity; cube position, Euler angles (xyz), velocities ``[N, 18]``."""
        s = self.sensors
        quat = sensordata[:, s["cube_quat"]]
        euler = Rotation.from_quat(quat, scalar_first=True).as_euler("xyz")
        parts = [super().observation(sensordata), sensordata[:, s["cube_pos"]], euler]
        parts += [sensordata[:, s["cube_linvel"]], sensordata[:, s["cube_angvel"]]]
        return np.concatenate(parts, axis=1)


class PandaReachDecoy(PandaReach):
    """PandaReach with a deceptive local optimum (spec section 11).

    A decoy ``d`` is drawn ``decoy_distance`` (0.08-0.12 m) from the start TCP position in a
    uniform direction, the goal ``g`` ``goal_distance`` (0.22-0.28 m) from it in a direction
    at least ``min_angle`` (135 degrees) away from the decoy's, both redrawn until they lie
    inside ``DECOY_WORKSPACE`` (so the directions that survive are not uniform: the box
    around the start favours goals toward the arm's base, -x, and decoys toward +x). Reward: ``dense`` =
    ``-min(|x - g|, |x - d| + delta)``: from the start it rises toward the decoy, worth
    ``-delta`` per step, and reaching the goal (worth 0) means passing through worse reward
    first; ``sparse`` = 0 within the threshold of the goal, ``-delta_sparse`` within it of the
    decoy, else -1. ``success`` = ``|x - g| < 0.05``, ``trapped`` = ``|x - d| < 0.05``.
    The observation is Reach's plus the decoy position.
    """

    with_decoy = True
    sensors = DECOY_SENSORS
    observation_layout = PandaReach.observation_layout + Layout(("decoy_pos", 3))
    flags = ("success", "trapped")

    def __init__(
        self,
        *args,
        delta: float = DECOY_DELTA,
        delta_sparse: float = DECOY_DELTA_SPARSE,
        decoy_distance=DECOY_DISTANCE,
        goal_distance=DECOY_GOAL_DISTANCE,
        min_angle: float = DECOY_MIN_ANGLE,
        **kwargs,
    ):
        super().__init__(*args, **kwargs)
        for name, value in (("delta", delta), ("delta_sparse", delta_sparse)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        self.decoy_distance = _range(decoy_distance, "decoy_distance")
        self.goal_distance = _range(goal_distance, "goal_distance")
        if not 0 <= min_angle <= 180:
            raise ValueError(f"min_angle must be in [0, 180] degrees, got {min_angle!r}")
        self.delta, self.delta_sparse, self.min_angle = float(delta), float(delta_sparse), min_angle

    def reset_episode(self, physics, random: np.random.RandomState) -> None:
        """Neutral arm; goal and decoy drawn together (:meth:`sample_targets`)."""
        physics.data.qpos[:7] = NEUTRAL_QPOS
        physics.data.ctrl[:7] = NEUTRAL_QPOS
        goal, decoy = self.sample_targets(random)
        physics.data.mocap_pos[0] = goal
        physics.data.mocap_pos[1] = decoy

    def sample_targets(self, random: np.random.RandomState) -> tuple[np.ndarray, np.ndarray]:
        """``(goal, decoy)``: directions uniform on the sphere (the goal's on the cap of
        half-angle ``180 - min_angle`` around the decoy's opposite), distances uniform in
        their ranges; redrawn until both lie inside ``DECOY_WORKSPACE``. Each try makes all its
        draws first, in the stream's order; a decoy outside skips the goal's arithmetic.

        The draws are numpy's own calls; the arithmetic runs on plain floats, each operation
        the one numpy made on the try's 3-vectors (one ufunc each, which no compiler fuses),
        so the bits are the first version's on any CPU (``tests/test_envs.py``): a norm is the
        square root of numpy's ``dot`` (as ``numpy.linalg.norm``), cos and sin are numpy's."""
        cos_max = float(np.cos(np.radians(180.0 - self.min_angle)))
        # The decoy's distance, then the goal's direction (the cos of its angle to -u, uniform
        # in [cos_max, 1], and its azimuth) and distance.
        ranges = (self.decoy_distance, (cos_max, 1.0), (0.0, 2 * np.pi), self.goal_distance)
        for _ in range(10_000):
            u = random.normal(size=3)
            u /= math.sqrt(u.dot(u))
            far, cos, phi, reach = (random.uniform(low, high) for low, high in ranges)
            u = u.tolist()
            decoy = [p + far * a for p, a in zip(START_TCP, u, strict=True)]
            if not _in_decoy_workspace(decoy):
                continue
            e1 = np.array(_cross(u, (1.0, 0.0, 0.0) if abs(u[0]) < 0.9 else (0.0, 1.0, 0.0)))
            e1 = (e1 / math.sqrt(e1.dot(e1))).tolist()
            e2 = _cross(u, e1)
            sin = math.sqrt(max(0.0, 1.0 - cos * cos))
            c, s = np.cos(phi), np.sin(phi)
            goal = [
                p + reach * (-cos * a + sin * (c * b + s * d))
                for p, a, b, d in zip(START_TCP, u, e1, e2, strict=True)
            ]
            if _in_decoy_workspace(goal):
                return np.array(goal), np.array(decoy)
        raise RuntimeError(
            "no goal and decoy inside the workspace in 10,000 draws: check the ranges"
        )

    def decoy_position(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The decoy ``[N, 3]`` from the observation entry."""
        return obs["observation"][:, self.observation_layout["decoy_pos"]]

    def observation(self, sensordata: np.ndarray) -> np.ndarray:
        """TCP position and velocity, decoy position ``[N, 9]``."""
        return np.concatenate(
            [super().observation(sensordata), sensordata[:, self.sensors["decoy_pos"]]], 1
        )

    def observe(self, sensordata: np.ndarray, goal: np.ndarray) -> dict[str, np.ndarray]:
        """Reach's entries plus ``trapped``: within the threshold of the decoy."""
        obs = super().observe(sensordata, goal)
        to_decoy = self.distance(obs["achieved_goal"], self.decoy_position(obs))
        obs["trapped"] = (to_decoy < self.distance_threshold)[:, None]
        return obs

    def reward_of(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """``-min(|x - g|, |x - d| + delta)`` (dense); 0 / ``-delta_sparse`` / -1 (sparse)."""
        to_goal = self.distance(obs["achieved_goal"], obs["desired_goal"])
        to_decoy = self.distance(obs["achieved_goal"], self.decoy_position(obs))
        if self.reward_type == "sparse":
            near_goal, near_decoy = (
                to_goal < self.distance_threshold,
                to_decoy < self.distance_threshold,
            )
            return np.where(near_goal, 0.0, np.where(near_decoy, -self.delta_sparse, -1.0))
        return -np.minimum(to_goal, to_decoy + self.delta)


def _cross(a, b) -> list[float]:
    """``a x b`` of two 3-vectors of floats: ``numpy.cross``'s products and differences (so
    the same bits) without its per-call axis handling."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _in_decoy_workspace(p) -> bool:
    low, high = DECOY_WORKSPACE
    return all(lo <= x <= hi for x, lo, hi in zip(p, low, high, strict=True))


def _range(value, what: str) -> tuple[float, float]:
    if isinstance(value, (int, float, str)) or len(value) != 2:
        raise ValueError(f"{what} must be [low, high], got {value!r}")
    low, high = (float(v) for v in value)
    if not 0 <= low <= high:
        raise ValueError(f"{what} must be [low, high] with 0 <= low <= high, got {value!r}")
    return low, high


def gather(physics_list) -> tuple[np.ndarray, np.ndarray]:
    """Stack ``sensordata [N, k]`` and goal positions ``[N, 3]`` of several physics copies."""
    sensordata = np.stack([p.data.sensordata for p in physics_list])
    goal = np.stack([p.data.mocap_pos[0] for p in physics_list])
    return sensordata, goal


def check_action(action: np.ndarray, num_envs: int) -> np.ndarray:
    """Reject wrong shapes and non-finite actions; out-of-range values are clipped later."""
    if action.shape != (num_envs, 3):
        raise ValueError(
            f"action must have shape {(num_envs, 3)} (or (3,) per copy), got {action.shape}"
        )
    if not np.isfinite(action).all():
        raise ValueError("action contains NaN or inf")
    return action
