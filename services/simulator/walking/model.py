"""Walking model: a ModelConfig (servo gains, friction, timestep, torso mass) in -> the compiled MuJoCo model out.

The MJCF is generated from ``common.biped.LINKS`` and nothing else: the BODY on a free joint,
one body per link at its offset with one hinge about its axis (range, damping, armature), the
inertial of each link exactly as the table gives it (mass, centre of mass, the principal
moments of `Link.inertia`; frames are parallel at the zero pose, so no rotation), hence MuJoCo's
subtree centre of mass is ``biped.center_of_mass`` (tests/unit/test_walking_world.py holds them
together). Each link is drawn as its `size` box at its centre of mass, without collisions; each
foot link's box is the sole (``biped.FOOT_SIZE``, its underside centred on ``biped.sole_pose``'s
point), the only robot geom that collides, and only with the floor (contype/conaffinity bits:
soles never touch each other; a fallen robot sinks through the floor, the episode has ended).

Sensors: a touch zone centred on each sole corner (MuJoCo's box-plane contacts sit at the box's
vertices, so each corner's contact force lands in its own zone); an IMU site on the BODY with
gyro, accelerometer and framequat; subtreecom and subtreelinvel of the BODY (whole-body CoM and
its velocity). Servos are position actuators (kp, force limit) on every joint, OP3-class.
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco

from common import biped
from services.simulator.walking import constants as c

BIT_FLOOR = 1
BIT_SOLE = 2
TOUCH_DEPTH_M = biped.FOOT_SIZE[2]
"""half height of each corner's touch zone around the sole's underside, metres"""
LINK_RGBA = "0.7 0.7 0.75 1"
SOLE_RGBA = "0.25 0.3 0.45 1"
FLOOR_RGBA = "0.85 0.85 0.8 1"


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """The parameters that change the compiled model (WalkingParams.model_config)."""

    timestep_s: float = 0.001
    """physics timestep, seconds"""
    friction: float = 1.0
    """sole-floor sliding friction coefficient"""
    torso_mass_scale: float = 1.0
    """scales the WAIST link's (chest, arms' and head's carrier) mass and inertia"""
    servo_kp: float = biped.SERVO_KP
    """position servo stiffness, newton metres per radian"""
    servo_force_nm: float = biped.SERVO_TORQUE
    """servo torque limit, newton metres"""
    joint_damping: float = biped.SERVO_DAMPING
    """joint viscous damping, newton metre seconds per radian"""
    joint_armature: float = biped.SERVO_ARMATURE
    """rotor inertia reflected at each joint, kilogram square metres"""


def _v(values) -> str:
    return " ".join(repr(float(x)) for x in values)


def _children(link_id: int):
    i = biped.LINKS[link_id - 1].child
    while i:
        yield biped.LINKS[i - 1]
        i = biped.LINKS[i - 1].sister


def _side_of(link: biped.Link) -> str | None:
    for side, name in biped.FOOT_LINK.items():
        if link.name == name:
            return side
    return None


def _body_xml(link: biped.Link, cfg: ModelConfig, indent: str) -> list[str]:
    mass, inertia = link.mass, link.inertia
    if link.name == "WAIST":
        mass, inertia = mass * cfg.torso_mass_scale, tuple(x * cfg.torso_mass_scale for x in inertia)
    lines = [f'{indent}<body name="{c.body(link.name)}" pos="{_v(link.offset)}">',
             f'{indent}  <inertial pos="{_v(link.com)}" mass="{mass!r}" diaginertia="{_v(inertia)}"/>']
    if link.axis:
        axis = [0, 0, 0]
        axis[biped.AXES[link.axis]] = 1
        lines.append(f'{indent}  <joint name="{c.joint(link.name)}" type="hinge" axis="{_v(axis)}" '
                     f'range="{_v(link.range)}" limited="true"/>')
    else:
        lines.append(f'{indent}  <freejoint name="{c.ROOT_JOINT}"/>')
        lines.append(f'{indent}  <site name="{c.IMU_SITE}" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>')
    side = _side_of(link)
    if side is None:
        lines.append(f'{indent}  <geom name="{c.visual_geom(link.name)}" type="box" size="{_v(link.size)}" '
                     f'pos="{_v(link.com)}" contype="0" conaffinity="0" rgba="{LINK_RGBA}"/>')
    else:
        fx, fy, fz = biped.FOOT_SIZE
        z0 = -biped.ANKLE_TO_SOLE
        cx = biped.FOOT_CENTER_X
        lines.append(f'{indent}  <geom name="{c.sole_geom(side)}" type="box" size="{_v(biped.FOOT_SIZE)}" '
                     f'pos="{_v((cx, 0.0, z0 + fz))}" contype="{BIT_SOLE}" conaffinity="{BIT_FLOOR}" '
                     f'friction="{cfg.friction!r} 0.005 0.0001" rgba="{SOLE_RGBA}"/>')
        lines.append(f'{indent}  <site name="{c.sole_site(side)}" pos="{_v((cx, 0.0, z0))}" size="0.003" rgba="0 0 0 0"/>')
        for corner, (sx, sy) in zip(c.CORNERS, c.CORNER_SIGNS):
            # A zone reaching half the sole inwards and as far outwards: it holds its corner's vertex contact only.
            lines.append(f'{indent}  <site name="{c.corner_site(side, corner)}" type="box" '
                         f'pos="{_v((cx + sx * fx, sy * fy, z0))}" size="{_v((fx / 2, fy / 2, TOUCH_DEPTH_M))}" '
                         f'rgba="0 0 0 0"/>')
    for child in _children(link.id):
        lines.extend(_body_xml(child, cfg, indent + "  "))
    lines.append(f"{indent}</body>")
    return lines


def mjcf(cfg: ModelConfig) -> str:
    """The world's MJCF text under `cfg` (the BODY at the origin; reset poses it)."""
    base = biped.LINKS[0]
    lines = [
        '<mujoco model="walking">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{cfg.timestep_s!r}" integrator="implicitfast"/>',
        "  <worldbody>",
        f'    <geom name="{c.FLOOR}" type="plane" size="0 0 0.05" contype="{BIT_FLOOR}" conaffinity="{BIT_SOLE}" '
        f'friction="{cfg.friction!r} 0.005 0.0001" rgba="{FLOOR_RGBA}"/>',
        *_body_xml(base, cfg, "    "),
        "  </worldbody>",
        "  <default>",
        f'    <joint damping="{cfg.joint_damping!r}" armature="{cfg.joint_armature!r}"/>',
        "  </default>",
        "  <actuator>",
    ]
    for name in biped.JOINT_NAMES:
        lo, hi = biped.link(name).range
        lines.append(f'    <position name="{c.actuator(name)}" joint="{c.joint(name)}" kp="{cfg.servo_kp!r}" '
                     f'ctrlrange="{lo!r} {hi!r}" forcerange="{-cfg.servo_force_nm!r} {cfg.servo_force_nm!r}"/>')
    lines += ["  </actuator>", "  <sensor>"]
    for side in c.SIDES:
        for corner in c.CORNERS:
            lines.append(f'    <touch name="{c.touch_sensor(side, corner)}" site="{c.corner_site(side, corner)}"/>')
    lines += [
        f'    <gyro name="{c.GYRO}" site="{c.IMU_SITE}"/>',
        f'    <accelerometer name="{c.ACCELEROMETER}" site="{c.IMU_SITE}"/>',
        f'    <framequat name="{c.IMU_QUAT}" objtype="site" objname="{c.IMU_SITE}"/>',
        f'    <subtreecom name="{c.COM_SENSOR}" body="{c.body(base.name)}"/>',
        f'    <subtreelinvel name="{c.COM_VEL_SENSOR}" body="{c.body(base.name)}"/>',
        "  </sensor>",
        "</mujoco>",
    ]
    return "\n".join(lines)


@functools.lru_cache(maxsize=8)
def build(cfg: ModelConfig = ModelConfig()) -> mujoco.MjModel:
    """The compiled model under `cfg` (cached and shared: treat it as read-only)."""
    return mujoco.MjModel.from_xml_string(mjcf(cfg))
