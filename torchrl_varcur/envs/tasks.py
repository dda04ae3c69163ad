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

import numpy as np
from dm_control import mjcf
from dm_control.suite import base
from dm_env import specs
from scipy.spatial.transform import Rotation

from torchrl_varcur.envs.controller import DifferentialIK
from torchrl_varcur.envs.panda_model import (
    CUBE_HALF_SIZE,
    NEUTRAL_QPOS,
    PHYSICS_TIMESTEP,
    PUSH_SENSORS,
    REACH_SENSORS,
    Layout,
)

# The tasks' numbers (panda-gym's), in one place.
EPISODE_STEPS = 50  # episodes end by truncation after 50 control steps
N_SUB_STEPS = 20  # 25 Hz control: 20 substeps of 2 ms
CONTROL_TIMESTEP = N_SUB_STEPS * PHYSICS_TIMESTEP
ACTION_SCALE = 0.05  # an action is an end-effector displacement of at most 5 cm per step
DISTANCE_THRESHOLD = 0.05  # success within 5 cm
GOAL_RANGE = 0.3
OBJECT_RANGE = 0.3
REWARD_TYPES = ("dense", "sparse")


class PandaPhysics(mjcf.Physics):
    """Physics of the Panda scenes. The tasks read many copies at once, as ``[N, k]``
    arrays of ``sensordata`` named by the scene's :class:`Layout` (``REACH_SENSORS``,
    ``PUSH_SENSORS``), rather than through per-copy accessors."""


class PandaReach(base.Task):
    """Move the tool centre point to a goal drawn uniformly in a 0.3 m cube above the table.

    Reward: ``dense`` = ``-d``, ``sparse`` = ``-(d > 0.05)``, with ``d`` the distance from the
    achieved to the desired goal; ``success`` = ``d < 0.05``. Episodes never terminate; the
    environment's time limit truncates them.
    """

    with_cube = False
    sensors = REACH_SENSORS
    #: The ``observation`` entry, by name.
    observation_layout = Layout(("tcp_pos", 3), ("tcp_linvel", 3))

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
        """``observation``, ``achieved_goal``, ``desired_goal`` and ``success`` (as 0./1.)."""
        obs = self.observe(*gather([physics]))
        return collections.OrderedDict((k, v[0].astype(np.float64)) for k, v in obs.items())

    def get_reward(self, physics):
        """``-distance`` (dense) or ``-(distance > threshold)`` (sparse)."""
        sensordata, goal = gather([physics])
        return float(self.reward(self.achieved_goal(sensordata), goal)[0])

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

    def observation(self, sensordata: np.ndarray) -> np.ndarray:
        """TCP position, velocity; cube position, Euler angles (xyz), velocities ``[N, 18]``."""
        s = self.sensors
        quat = sensordata[:, s["cube_quat"]]
        euler = Rotation.from_quat(quat, scalar_first=True).as_euler("xyz")
        parts = [super().observation(sensordata), sensordata[:, s["cube_pos"]], euler]
        parts += [sensordata[:, s["cube_linvel"]], sensordata[:, s["cube_angvel"]]]
        return np.concatenate(parts, axis=1)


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
