"""MJCF of a Franka Emika Panda on a table, composed with ``dm_control.mjcf``.

The arm is authored here from Franka's published kinematic and dynamic parameters
(modified Denavit-Hartenberg table of the Panda datasheet; link masses from the
identified dynamic parameters, Gaz et al., RA-L 2019). Geometry is capsules, not meshes:
the links carry mass and are drawn, but only the hand and the fingers collide, which is
all the Reach and Push tasks touch and keeps contact detection cheap.

The scene follows panda-gym v3: table top at ``z = 0``, arm base at ``(-0.6, 0, 0)``,
goals around the origin.
"""

from __future__ import annotations

import numpy as np
from dm_control import mjcf

# Modified DH table of the Panda (Craig convention): (a_{i-1}, d_i, alpha_{i-1}).
_DH = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
)
_FLANGE_D = 0.107
# Joint limits [rad] from the Panda datasheet.
JOINT_RANGES = np.array(
    [
        [-2.8973, 2.8973],
        [-1.7628, 1.7628],
        [-2.8973, 2.8973],
        [-3.0718, -0.0698],
        [-2.8973, 2.8973],
        [-0.0175, 3.7525],
        [-2.8973, 2.8973],
    ]
)
# Identified link masses [kg], links 1..7, and the hand with closed fingers.
_LINK_MASSES = (4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522)
_HAND_MASS = 0.73
# Visual capsules per link: (from, to) in the link frame, radius.
_LINK_CAPSULES = (
    ((0, 0, -0.19), (0, 0, -0.03), 0.06),
    ((0, 0, 0), (0, -0.2, 0), 0.06),
    ((0, 0, -0.12), (0.0825, 0, 0), 0.055),
    ((0, 0, 0), (-0.0825, 0.12, 0), 0.055),
    ((0, 0, -0.27), (0, 0, -0.02), 0.05),
    ((0, 0, 0), (0.088, 0, 0), 0.045),
    ((0, 0, -0.04), (0, 0, 0.08), 0.04),
)
# Servo gains per joint (stiffness [N m/rad], damping [N m s/rad]); with gravity
# compensation on the links they settle a 5 cm end-effector step within one 40 ms
# control period.
_KP = (4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0)
_KV = (200.0, 200.0, 150.0, 150.0, 60.0, 60.0, 60.0)
_ARMATURE = 0.1
# panda-gym's neutral joint configuration: hand above the table, fingers down.
NEUTRAL_QPOS = np.array([0.0, 0.41, 0.0, -1.85, 0.0, 2.26, 0.79])
# Tool centre point below the hand (panda_grasptarget in Franka's URDF).
_TCP_OFFSET = 0.1034

PHYSICS_TIMESTEP = 0.002
BASE_POSITION = (-0.6, 0.0, 0.0)
CUBE_HALF_SIZE = 0.02


class Layout:
    """Named consecutive slices of a flat vector (a scene's ``sensordata``, an observation).

    Examples:
        >>> layout = Layout(("tcp_pos", 3), ("tcp_linvel", 3))
        >>> layout["tcp_linvel"], layout.size
        (slice(3, 6, None), 6)
    """

    def __init__(self, *fields: tuple[str, int]):
        self.fields = tuple(fields)
        self._slices, start = {}, 0
        for name, size in self.fields:
            if name in self._slices:
                raise ValueError(f"duplicate field {name!r}")
            self._slices[name] = slice(start, start + size)
            start += size
        self.size = start

    def __getitem__(self, name: str) -> slice:
        return self._slices[name]

    def __add__(self, other: Layout) -> Layout:
        return Layout(*self.fields, *other.fields)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.fields)


#: ``sensordata`` of the Reach scene, of the Push scene (which adds the cube's, and the
#: number of contacts between the cube and the hand or its fingers), and of the Reach scene
#: with a decoy (which adds the decoy's position).
REACH_SENSORS = Layout(("tcp_pos", 3), ("tcp_linvel", 3))
PUSH_SENSORS = REACH_SENSORS + Layout(
    ("cube_pos", 3),
    ("cube_quat", 4),
    ("cube_linvel", 3),
    ("cube_angvel", 3),
    ("hand_cube_contacts", 1),
)
DECOY_SENSORS = REACH_SENSORS + Layout(("decoy_pos", 3))


def sensor_layout(with_cube: bool, with_decoy: bool = False) -> Layout:
    """The named ``sensordata`` layout of the scene :func:`build_scene` composes."""
    if with_cube and with_decoy:
        raise ValueError("the Panda scenes have a cube or a decoy, not both")
    return PUSH_SENSORS if with_cube else DECOY_SENSORS if with_decoy else REACH_SENSORS


def _dh_quat(alpha: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``alpha`` about x."""
    return np.array([np.cos(alpha / 2), np.sin(alpha / 2), 0.0, 0.0])


class PandaArm:
    """The 7-DoF Panda with a closed, rigid gripper as a reusable MJCF model part.

    Joint ``panda/joint{i}`` (i = 1..7) is driven by position servo ``panda/servo{i}``;
    site ``panda/tcp`` marks the tool centre point between the fingertips.
    """

    def __init__(self, name: str = "panda"):
        self.mjcf_model = mjcf.RootElement(model=name)
        default = self.mjcf_model.default
        default.joint.set_attributes(armature=_ARMATURE, damping=0.0, limited=True)
        default.geom.set_attributes(contype=0, conaffinity=0, rgba=(0.95, 0.95, 0.95, 1))
        parent = self.mjcf_model.worldbody.add("body", name="link0")
        parent.add(
            "geom",
            type="cylinder",
            size=(0.07, 0.07),
            pos=(0, 0, 0.07),
            mass=2.8,
            rgba=(0.2,) * 3 + (1,),
        )
        self.joints = []
        self.actuators = []
        for i, ((a, d, alpha), mass, (p0, p1, radius)) in enumerate(
            zip(_DH, _LINK_MASSES, _LINK_CAPSULES, strict=True), start=1
        ):
            # Modified DH: translate a along x_{i-1}, rotate alpha about x_{i-1}, then
            # translate d along the new z; the body frame is the joint frame.
            quat = _dh_quat(alpha)
            offset = np.array([a, 0.0, 0.0]) + _rotate_x(alpha) @ np.array([0.0, 0.0, d])
            body = parent.add("body", name=f"link{i}", pos=offset, quat=quat, gravcomp=1)
            joint = body.add("joint", name=f"joint{i}", axis=(0, 0, 1), range=JOINT_RANGES[i - 1])
            body.add("geom", type="capsule", fromto=(*p0, *p1), size=(radius,), mass=mass)
            self.joints.append(joint)
            self.actuators.append(
                self.mjcf_model.actuator.add(
                    "position",
                    name=f"servo{i}",
                    joint=joint,
                    kp=_KP[i - 1],
                    kv=_KV[i - 1],
                    ctrlrange=JOINT_RANGES[i - 1],
                )
            )
            parent = body
        self.hand = hand = parent.add(
            "body",
            name="hand",
            pos=(0, 0, _FLANGE_D),
            quat=(np.cos(-np.pi / 8), 0, 0, np.sin(-np.pi / 8)),
            gravcomp=1,
        )
        collide = dict(contype=1, conaffinity=1, condim=3, friction=(1.0, 0.005, 0.0001))
        hand.add(
            "geom",
            type="box",
            size=(0.02, 0.09, 0.03),
            pos=(0, 0, 0.03),
            mass=_HAND_MASS,
            **collide,
        )
        for side in (-1, 1):
            # Closed fingers: the pads meet at the hand's y = 0 plane.
            hand.add(
                "geom",
                name=f"finger_{'left' if side > 0 else 'right'}",
                type="box",
                size=(0.01, 0.008, 0.022),
                pos=(0, side * 0.008, _TCP_OFFSET - 0.02),
                mass=0.015,
                rgba=(0.3, 0.3, 0.3, 1),
                **collide,
            )
        self.tcp = hand.add(
            "site", name="tcp", pos=(0, 0, _TCP_OFFSET), size=(0.005,), rgba=(1, 0, 0, 1)
        )


def _rotate_x(alpha: float) -> np.ndarray:
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


_OVERVIEW_EYE = (0.55, -1.1, 0.75)
_OVERVIEW_TARGET = (-0.3, 0.0, 0.1)


def _look_at(eye, target) -> tuple[float, ...]:
    """Camera ``xyaxes`` for a camera at ``eye`` looking at ``target`` with z up."""
    forward = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    return (*right, *np.cross(right, forward))


def _marker(body, rgba) -> None:
    """A 2 cm sphere on a mocap body, drawn but never colliding (goal, decoy)."""
    body.add("geom", type="sphere", size=(0.02,), rgba=rgba, contype=0, conaffinity=0)


def build_scene(with_cube: bool, with_decoy: bool = False) -> mjcf.RootElement:
    """Compose the task scene: table, Panda on it, goal marker, and (Push) a 4 cm cube or
    (ReachDecoy) a second, red marker: the decoy (mocap body 1; the goal is mocap body 0).

    Sensors (world frame) in the order of :func:`sensor_layout`: ``tcp_pos``, ``tcp_linvel``
    and, with the cube, ``cube_pos``, ``cube_quat``, ``cube_linvel``, ``cube_angvel`` and
    ``hand_cube_contacts`` (MuJoCo's contact sensor: contacts between the cube and the hand
    body, fingers included), or with the decoy ``decoy_pos``.
    """
    layout = sensor_layout(with_cube, with_decoy)
    name = "panda_push" if with_cube else "panda_reach_decoy" if with_decoy else "panda_reach"
    scene = mjcf.RootElement(model=name)
    scene.option.set_attributes(
        timestep=PHYSICS_TIMESTEP, integrator="implicitfast", cone="pyramidal"
    )
    scene.compiler.set_attributes(angle="radian", autolimits=True)
    scene.visual.quality.shadowsize = 2048
    scene.asset.add(
        "texture",
        name="grid",
        type="2d",
        builtin="checker",
        rgb1=(0.35, 0.4, 0.45),
        rgb2=(0.3, 0.35, 0.4),
        width=256,
        height=256,
    )
    grid = scene.asset.add("material", name="grid", texture="grid", texrepeat=(8, 8))
    scene.worldbody.add("light", pos=(0, 0, 2.0), dir=(0, 0, -1), diffuse=(0.8, 0.8, 0.8))
    scene.worldbody.add(
        "geom",
        name="floor",
        type="plane",
        size=(2, 2, 0.1),
        pos=(0, 0, -0.4),
        material=grid,
        contype=0,
        conaffinity=0,
    )
    # panda-gym's table: 1.1 m x 0.7 m x 0.4 m, centred at x = -0.3, top at z = 0.
    scene.worldbody.add(
        "geom",
        name="table",
        type="box",
        size=(0.55, 0.35, 0.2),
        pos=(-0.3, 0, -0.2),
        rgba=(0.55, 0.45, 0.35, 1),
        contype=1,
        conaffinity=1,
        friction=(1.0, 0.005, 0.0001),
    )
    scene.worldbody.add(
        "camera",
        name="overview",
        pos=_OVERVIEW_EYE,
        xyaxes=_look_at(_OVERVIEW_EYE, _OVERVIEW_TARGET),
    )
    arm = PandaArm()
    frame = scene.attach(arm.mjcf_model)
    frame.pos = BASE_POSITION
    goal = scene.worldbody.add("body", name="goal", mocap=True)
    if with_cube:
        goal.add(
            "geom",
            type="box",
            size=(CUBE_HALF_SIZE,) * 3,
            rgba=(0.1, 0.9, 0.1, 0.35),
            contype=0,
            conaffinity=0,
        )
        cube = scene.worldbody.add("body", name="cube", pos=(0, 0, CUBE_HALF_SIZE))
        cube.add("freejoint", name="cube_joint")
        cube.add(
            "geom",
            type="box",
            size=(CUBE_HALF_SIZE,) * 3,
            mass=1.0,
            rgba=(0.1, 0.1, 0.9, 1),
            contype=1,
            conaffinity=1,
            condim=4,
            friction=(1.0, 0.005, 0.0001),
        )
    else:
        _marker(goal, (0.1, 0.9, 0.1, 0.35))
    if with_decoy:
        decoy = scene.worldbody.add("body", name="decoy", mocap=True)
        _marker(decoy, (0.9, 0.15, 0.1, 0.45))
    sources = {
        "tcp_pos": ("framepos", "site", arm.tcp),
        "tcp_linvel": ("framelinvel", "site", arm.tcp),
    }
    if with_cube:
        sources.update(
            cube_pos=("framepos", "body", cube),
            cube_quat=("framequat", "body", cube),
            cube_linvel=("framelinvel", "body", cube),
            cube_angvel=("frameangvel", "body", cube),
        )
    if with_decoy:
        sources["decoy_pos"] = ("framepos", "body", decoy)
    for name in layout.names:
        if name == "hand_cube_contacts":
            scene.sensor.add(
                "contact", name=name, body1=cube, body2=arm.hand, data="found", reduce="mindist"
            )
            continue
        kind, objtype, obj = sources[name]
        scene.sensor.add(kind, name=name, objtype=objtype, objname=obj)
    return scene
