"""Differential inverse kinematics: end-effector displacement -> joint position targets.

One damped-least-squares step per control period, vectorised over copies of the arm
(``[N, ...]`` arrays), so that the dm_control task (N = 1) and the batched TorchRL env
(N copies) run the very same controller.
"""

from __future__ import annotations

import mujoco
import numpy as np

from torchrl_varcur.envs.panda_model import JOINT_RANGES

# Gripper pointing down (panda-gym's fixed end-effector orientation, a half turn about x).
TCP_DOWN = np.diag([1.0, -1.0, -1.0])
_DAMPING = 1e-2
# Franka's joint velocity limits [rad/s]: a step's joint motion is scaled (direction kept)
# to stay within them, which also bounds the damped inverse near singular configurations.
JOINT_VELOCITY_LIMITS = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])


class DifferentialIK:
    """Maps actions in [-1, 1]^3 to joint targets ``q + J^+ e`` (damped least squares).

    ``e`` stacks the position error to the target ``p + max_displacement * a`` (z clipped to the table
    top, as panda-gym does) and the orientation error to ``TCP_DOWN``;
    ``J^+ = J^T (J J^T + lambda^2 I)^-1``. The step is scaled to Franka's joint velocity
    limits over one control period, and the targets are clipped to the joint limits.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        control_timestep: float,
        max_displacement: float,
        site: str = "panda/tcp",
        n_arm: int = 7,
    ):
        self.model = model
        self.site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        if self.site_id < 0:
            raise ValueError(f"site {site!r} not in the model")
        self.n_arm = n_arm
        self.max_displacement = float(max_displacement)
        self.max_step = JOINT_VELOCITY_LIMITS * control_timestep
        # The arm's joints come first in the scene: their qpos and dof addresses are 0..6.
        if not (model.jnt_qposadr[:n_arm] == np.arange(n_arm)).all():
            raise ValueError("the arm's joints must be the model's first joints")

    def read(self, datas) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Gather ``qpos [N,7]``, Jacobian ``[N,6,7]``, TCP ``[N,3]`` and its frame ``[N,3,3]``
        (``datas``: the copies' ``MjData``, or their :meth:`bind` views, read faster)."""
        views = datas if isinstance(datas, ArmViews) else self.bind(datas)
        n = len(views.rows)
        jac = np.empty((n, 6, self.model.nv))
        qpos = np.empty((n, self.n_arm))
        pos = np.empty((n, 3))
        xmat = np.empty((n, 9))
        jac_site, model, sid = mujoco.mj_jacSite, self.model, self.site_id
        for i, (d, q, p, x) in enumerate(views.rows):
            jac_site(model, d, jac[i, :3], jac[i, 3:], sid)
            qpos[i], pos[i], xmat[i] = q, p, x
        return qpos, jac[:, :, : self.n_arm], pos, xmat.reshape(n, 3, 3)

    def bind(self, datas) -> ArmViews:
        """The copies' arrays this controller reads, as views taken once (:class:`ArmViews`)."""
        return ArmViews(datas, self.site_id, self.n_arm)

    def joint_targets(self, action: np.ndarray, datas) -> np.ndarray:
        """Joint position targets ``[N, 7]`` for actions ``[N, 3]`` (clipped to [-1, 1])."""
        qpos, jac, pos, xmat = self.read(datas)
        err = np.empty((len(datas), 6))
        err[:, :3] = self.max_displacement * np.clip(action, -1.0, 1.0)
        # Keep the target above the table top: z_target = max(z + dz, 0).
        err[:, 2] = np.maximum(err[:, 2], -pos[:, 2])
        # Orientation error as a rotation vector (small-angle): 1/2 sum_k r_k x r*_k.
        err[:, 3:] = 0.5 * np.einsum("ijk,njm,km->ni", _LEVI_CIVITA, xmat, TCP_DOWN)
        jac_t = jac.transpose(0, 2, 1)
        jjt = jac @ jac_t + _DAMPING**2 * np.eye(6)
        dq = (jac_t @ np.linalg.solve(jjt, err[..., None]))[..., 0]
        dq /= np.maximum(1.0, np.abs(dq / self.max_step).max(axis=1, keepdims=True))
        return np.clip(qpos + dq, JOINT_RANGES[:, 0], JOINT_RANGES[:, 1])


class ArmViews:
    """Per copy: its ``MjData`` and numpy views of the arm's ``qpos``, the TCP site's
    position and frame, taken once (MuJoCo's arrays live as long as their ``MjData``): a
    step's read then costs no attribute lookups per copy. ``ctrl`` holds views of each
    copy's arm controls, for writing the targets. Views are not copied with their data: after
    a copy or a pickle take new ones (:class:`~torchrl_varcur.envs.PandaBatchEnv` does)."""

    def __init__(self, datas, site_id: int, n_arm: int):
        self.rows = [(d, d.qpos[:n_arm], d.site_xpos[site_id], d.site_xmat[site_id]) for d in datas]
        self.ctrl = [d.ctrl[:n_arm] for d in datas]

    def __len__(self) -> int:
        return len(self.rows)


def _levi_civita() -> np.ndarray:
    eps = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        eps[i, j, k], eps[i, k, j] = 1.0, -1.0
    return eps


_LEVI_CIVITA = _levi_civita()
