"""The 21-DOF small biped as data: its link tree (Yu, Zhang & Bo 2018, Table 1) in, forward kinematics and
whole-body centre of mass out.

Both the walking world (which builds its MJCF from `LINKS`) and the gait planner (leg IK, whole-body CoM
correction) read this one description, so the plan and the physics cannot disagree about the robot.

The tree follows the seed's genealogical data list: every link has an ID, a name, a *sister* (the next
link with the same parent, 0 for none) and a *child* (its first child, 0 for none); link 1 is the BODY
(the pelvis, on a free joint). Each other link holds one hinge joint, at its frame's origin, about one
axis of its frame. The seed's list has 20 joints; the waist yaw joint (its 21st DOF) sits between the
pelvis and the chest, which carries the arms and the head. All frames are parallel at the zero pose:
x forward, y left, z up (ROS REP 103). Units: metres, kilograms, radians.

Dimensions and masses are those of an OP3-class 2.78 kg robot: legs 1.16 kg of it, hip-to-ankle 0.22 m,
ankle-to-sole 0.0305 m, hips 0.074 m apart.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
from numpy.typing import ArrayLike, NDArray

AXES = {"x": 0, "y": 1, "z": 2}


@dataclasses.dataclass(frozen=True)
class Link:
    """One row of the link table: a rigid link and the hinge joint at its origin."""

    id: int
    name: str
    sister: int
    """next link with the same parent (0: none)"""
    child: int
    """first child (0: none)"""
    axis: str
    """hinge axis in the link frame ("x", "y", "z"; "" for the BODY, which has no joint)"""
    offset: tuple[float, float, float]
    """origin of this link's frame (its joint) in the parent's frame at the zero pose, metres"""
    mass: float
    """kilograms"""
    com: tuple[float, float, float]
    """centre of mass in the link frame, metres"""
    size: tuple[float, float, float]
    """half extents of the box whose uniform density gives the link's inertia (and its drawn shape), metres"""
    range: tuple[float, float] = (-np.pi, np.pi)
    """joint limits, radians"""

    @property
    def inertia(self) -> tuple[float, float, float]:
        """Principal moments about the centre of mass (a uniform box of `size`), kg m^2."""
        a, b, c = (2 * s for s in self.size)
        m = self.mass / 12.0
        return (m * (b * b + c * c), m * (a * a + c * c), m * (a * a + b * b))


HIP_Y = 0.037
"""half the distance between the hip joints, metres"""
THIGH = 0.11
"""hip pitch axis to knee axis, metres"""
SHIN = 0.11
"""knee axis to ankle axis, metres"""
ANKLE_TO_SOLE = 0.0305
"""ankle axes to the sole's underside, metres"""
FOOT_SIZE = (0.06, 0.035, 0.005)
"""half extents of the sole box (length, width, thickness), metres"""
FOOT_CENTER_X = 0.0
"""sole centre ahead of the ankle axis, metres"""
LEG_REACH = THIGH + SHIN
"""hip-to-ankle distance with the knee straight, metres"""
SERVO_TORQUE = 5.0
"""every joint servo's torque limit, newton metres (OP3-class servos)"""
SERVO_KP = 21.0
"""every joint servo's position stiffness (torque = SERVO_KP x (target - angle)), newton metres per radian"""
SERVO_DAMPING = 1.08
"""viscous damping at every joint (the servo's gearbox), newton metre seconds per radian"""
SERVO_SPEED = SERVO_TORQUE / SERVO_DAMPING
"""the fastest a servo turns (its whole torque against its joint damping, 4.63 rad/s), radians per second"""
SERVO_ARMATURE = 0.045
"""rotor inertia reflected at every joint, kilogram square metres"""

_KNEE = (0.0, 2.6)
_R, _L = -1.0, 1.0


def _leg(side: float, first: int, sister: int) -> list[Link]:
    p = "R" if side < 0 else "L"
    i = first
    return [
        Link(i, f"{p}LEG_Z", sister, i + 1, "z", (0.0, side * HIP_Y, 0.0), 0.03, (0.0, 0.0, 0.01), (0.02, 0.015, 0.01),
             (-1.0, 1.0)),
        Link(i + 1, f"{p}LEG_X", 0, i + 2, "x", (0.0, 0.0, 0.0), 0.12, (0.0, 0.0, 0.0), (0.03, 0.02, 0.02), (-0.8, 0.8)),
        Link(i + 2, f"{p}LEG_Y", 0, i + 3, "y", (0.0, 0.0, 0.0), 0.15, (0.0, 0.0, -0.055), (0.02, 0.02, 0.055),
             (-1.8, 1.8)),
        Link(i + 3, f"{p}KNEE", 0, i + 4, "y", (0.0, 0.0, -THIGH), 0.13, (0.0, 0.0, -0.055), (0.02, 0.02, 0.055),
             _KNEE),
        Link(i + 4, f"{p}FOOT_Y", 0, i + 5, "y", (0.0, 0.0, -SHIN), 0.10, (0.0, 0.0, 0.0), (0.025, 0.02, 0.02),
             (-1.5, 1.5)),
        Link(i + 5, f"{p}FOOT_X", 0, 0, "x", (0.0, 0.0, 0.0), 0.05,
             (FOOT_CENTER_X, 0.0, -ANKLE_TO_SOLE + FOOT_SIZE[2]), FOOT_SIZE, (-0.8, 0.8)),
    ]


def _arm(side: float, first: int, sister: int) -> list[Link]:
    p = "R" if side < 0 else "L"
    i = first
    return [
        Link(i, f"{p}ARM_Y", sister, i + 1, "y", (0.0, side * 0.08, 0.14), 0.06, (0.0, side * 0.01, 0.0),
             (0.015, 0.02, 0.015)),
        Link(i + 1, f"{p}ARM_X", 0, i + 2, "x", (0.0, side * 0.02, 0.0), 0.07, (0.0, 0.0, -0.055),
             (0.015, 0.015, 0.055)),
        Link(i + 2, f"{p}HAND", 0, 0, "y", (0.0, 0.0, -0.11), 0.07, (0.0, 0.0, -0.05), (0.015, 0.015, 0.05),
             (-2.5, 0.2)),
    ]


LINKS: tuple[Link, ...] = (
    Link(1, "BODY", 0, 2, "", (0.0, 0.0, 0.0), 0.25, (0.0, 0.0, 0.015), (0.04, 0.06, 0.02)),
    Link(2, "WAIST", 11, 3, "z", (0.0, 0.0, 0.03), 0.80, (0.0, 0.0, 0.08), (0.045, 0.07, 0.07), (-1.0, 1.0)),
    *_arm(_R, 3, 6),
    *_arm(_L, 6, 9),
    Link(9, "HEAD_Z", 0, 10, "z", (0.0, 0.0, 0.17), 0.03, (0.0, 0.0, 0.01), (0.015, 0.015, 0.01), (-1.5, 1.5)),
    Link(10, "HEAD_Y", 0, 0, "y", (0.0, 0.0, 0.02), 0.14, (0.0, 0.0, 0.04), (0.04, 0.045, 0.04), (-0.8, 0.8)),
    *_leg(_R, 11, 17),
    *_leg(_L, 17, 0),
)
"""the link table, by ID (LINKS[i - 1] has ID i); BODY's children: WAIST, RLEG_Z, LLEG_Z (sisters);
WAIST's: RARM_Y, LARM_Y, HEAD_Z"""

JOINT_NAMES: tuple[str, ...] = tuple(link.name for link in LINKS[1:])
"""the 21 joints, in the order of every (..., 21) joint array (link IDs 2..22)"""
N_JOINTS = len(JOINT_NAMES)
LEGS = {"left": tuple(JOINT_NAMES.index(f"LLEG_{a}") for a in "ZXY") + tuple(
    JOINT_NAMES.index(n) for n in ("LKNEE", "LFOOT_Y", "LFOOT_X")),
        "right": tuple(JOINT_NAMES.index(f"RLEG_{a}") for a in "ZXY") + tuple(
    JOINT_NAMES.index(n) for n in ("RKNEE", "RFOOT_Y", "RFOOT_X"))}
"""per leg: the indices (into JOINT_NAMES) of hip Z, X, Y, knee, ankle Y, X"""
FOOT_LINK = {"left": "LFOOT_X", "right": "RFOOT_X"}
"""the link that carries each sole"""
TOTAL_MASS = float(sum(link.mass for link in LINKS))


def link(name: str) -> Link:
    for lk in LINKS:
        if lk.name == name:
            return lk
    raise KeyError(f"no link {name!r}; links: {', '.join(lk.name for lk in LINKS)}")


def parents() -> tuple[int, ...]:
    """Parent ID of every link (0 for BODY), derived from the sister/child lists as the seed's table reads."""
    parent = [0] * (len(LINKS) + 1)

    def walk(pid: int, first: int) -> None:
        i = first
        while i:
            parent[i] = pid
            walk(i, LINKS[i - 1].child)
            i = LINKS[i - 1].sister

    walk(1, LINKS[0].child)
    return tuple(parent[1:])


def depth_first() -> Iterator[Link]:
    """Links in the seed's traversal order: a link, then its children, then its sisters."""

    def walk(i: int) -> Iterator[Link]:
        while i:
            yield LINKS[i - 1]
            yield from walk(LINKS[i - 1].child)
            i = LINKS[i - 1].sister

    return walk(1)


_PARENT = parents()


def _axis_rot(axis: str, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 3, 3) rotations about one frame axis by angles q (...)."""
    c, s = np.cos(q), np.sin(q)
    R = np.zeros(q.shape + (3, 3))
    i = AXES[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    return R


def forward_kinematics(joints: ArrayLike, base_pos: ArrayLike = (0.0, 0.0, 0.0),
                       base_rot: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Every link frame's pose in the world, batched.

    joints: (..., 21) angles (JOINT_NAMES order); base_pos (..., 3) and base_rot (..., 3, 3) the BODY
    frame's pose (default: identity). Returns (pos (..., 22, 3), rot (..., 22, 3, 3)), link ID i at index i - 1.
    """
    q = np.asarray(joints, dtype=np.float64)
    if q.shape[-1:] != (N_JOINTS,):
        raise ValueError(f"joints must have shape (..., {N_JOINTS}), got {q.shape}")
    lead = q.shape[:-1]
    bp = np.broadcast_to(np.asarray(base_pos, dtype=np.float64), lead + (3,))
    br = np.broadcast_to(np.eye(3) if base_rot is None else np.asarray(base_rot, dtype=np.float64), lead + (3, 3))
    pos = np.empty(lead + (len(LINKS), 3))
    rot = np.empty(lead + (len(LINKS), 3, 3))
    pos[..., 0, :] = bp
    rot[..., 0, :, :] = br
    for lk in LINKS[1:]:  # IDs increase from parent to child, so parents are done first
        pi = _PARENT[lk.id - 1] - 1
        Rp = rot[..., pi, :, :]
        pos[..., lk.id - 1, :] = pos[..., pi, :] + Rp @ np.asarray(lk.offset)
        rot[..., lk.id - 1, :, :] = Rp @ _axis_rot(lk.axis, q[..., lk.id - 2])
    return pos, rot


_COM = np.array([lk.com for lk in LINKS])
_MASS = np.array([lk.mass for lk in LINKS])


def center_of_mass(joints: ArrayLike, base_pos: ArrayLike = (0.0, 0.0, 0.0),
                   base_rot: ArrayLike | None = None) -> NDArray[np.float64]:
    """(..., 3) whole-body centre of mass in the world (same arguments as `forward_kinematics`)."""
    pos, rot = forward_kinematics(joints, base_pos, base_rot)
    coms = pos + np.einsum("...lij,lj->...li", rot, _COM)
    return np.einsum("...li,l->...i", coms, _MASS) / TOTAL_MASS


def sole_pose(joints: ArrayLike, side: str, base_pos: ArrayLike = (0.0, 0.0, 0.0),
              base_rot: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(position (..., 3), rotation (..., 3, 3)) of one sole's centre on its underside, in the world."""
    pos, rot = forward_kinematics(joints, base_pos, base_rot)
    i = link(FOOT_LINK[side]).id - 1
    off = np.array([FOOT_CENTER_X, 0.0, -ANKLE_TO_SOLE])
    return pos[..., i, :] + rot[..., i, :, :] @ off, rot[..., i, :, :]


# --- leg inverse kinematics and the standing pose (added for the gait planner and the walking world) ---

_HIP_OFFSET = {"left": np.array([0.0, HIP_Y, 0.0]), "right": np.array([0.0, -HIP_Y, 0.0])}
_SOLE_IN_FOOT = np.array([FOOT_CENTER_X, 0.0, -ANKLE_TO_SOLE])


def leg_ik(side: str, pelvis_pos: ArrayLike, pelvis_rot: ArrayLike, sole_pos: ArrayLike,
           sole_rot: ArrayLike) -> NDArray[np.float64]:
    """(..., 6) leg angles (hip Z, X, Y, knee, ankle Y, X: the order of `LEGS[side]`) that put one sole's
    centre at `sole_pos` (..., 3) with rotation `sole_rot` (..., 3, 3), the BODY frame at `pelvis_pos` (..., 3),
    `pelvis_rot` (..., 3, 3); batched over the leading axes.

    Closed form of Kajita's textbook (Kajita et al., "Introduction to Humanoid Robotics", sec. 2.5): the hip
    axes intersect and the ankle axes intersect, so the knee follows from the hip-ankle distance, the ankle
    from that vector seen in the foot frame, and the hip from the remaining rotation. Knee bent forward
    (angle >= 0). Raises ValueError if any target is beyond the leg's reach (hip to ankle > THIGH + SHIN).
    """
    if side not in _HIP_OFFSET:
        raise ValueError(f"side: {side!r} is not 'left' or 'right'")
    pp = np.asarray(pelvis_pos, dtype=np.float64)
    pr = np.asarray(pelvis_rot, dtype=np.float64)
    sp = np.asarray(sole_pos, dtype=np.float64)
    sr = np.asarray(sole_rot, dtype=np.float64)
    for name, a, tail in (("pelvis_pos", pp, (3,)), ("pelvis_rot", pr, (3, 3)), ("sole_pos", sp, (3,)),
                          ("sole_rot", sr, (3, 3))):
        if a.shape[a.ndim - len(tail):] != tail:
            raise ValueError(f"{name}: shape {a.shape} does not end in {tail}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: holds NaN or inf")
    hip = pp + pr @ _HIP_OFFSET[side]
    ankle = sp - sr @ _SOLE_IN_FOOT
    # hip relative to the ankle, in the foot (ankle-roll) frame
    r = np.einsum("...ji,...j->...i", sr, hip - ankle)
    c = np.linalg.norm(r, axis=-1)
    if np.any(c > LEG_REACH * (1 + 1e-12)):
        worst = float(np.max(c))
        raise ValueError(f"sole_pos: {int(np.sum(c > LEG_REACH))} target(s) beyond the leg's reach "
                         f"(hip to ankle up to {worst:.4f} m, at most {LEG_REACH:.4f} m)")
    a, b = THIGH, SHIN
    cos4 = np.clip((c * c - a * a - b * b) / (2 * a * b), -1.0, 1.0)
    q4 = np.arccos(cos4)  # knee: |hip - ankle|^2 = A^2 + B^2 + 2AB cos q4
    q6 = np.arctan2(r[..., 1], r[..., 2])  # ankle roll
    zp = np.sqrt(r[..., 1] ** 2 + r[..., 2] ** 2)
    q5 = np.arctan2(-a * np.sin(q4), a * cos4 + b) - np.arctan2(r[..., 0], zp)  # ankle pitch
    # what the hip must do: Rz(q1) Rx(q2) Ry(q3) = pelvis_rot^T sole_rot Rx(-q6) Ry(-(q4 + q5))
    m = np.einsum("...ji,...jk->...ik", pr, sr) @ _axis_rot("x", -q6) @ _axis_rot("y", -(q4 + q5))
    q1 = np.arctan2(-m[..., 0, 1], m[..., 1, 1])
    q2 = np.arctan2(m[..., 2, 1], -m[..., 0, 1] * np.sin(q1) + m[..., 1, 1] * np.cos(q1))
    q3 = np.arctan2(-m[..., 2, 0], m[..., 2, 2])
    return np.stack([q1, q2, q3, q4, q5, q6], axis=-1)


_ARM_SPREAD = 0.15
"""shoulder roll that holds the hanging arms slightly away from the body in the standing pose, radians"""


def standing_pose(com_height: float = 0.21, step_width: float = 0.074) -> tuple[NDArray[np.float64],
                                                                               NDArray[np.float64]]:
    """(joints (21,), pelvis_pos (3,)): both soles flat on z = 0 at y = +-step_width / 2 (x = 0), torso upright,
    the whole-body CoM at (0, 0, com_height) above the feet's midpoint; arms hanging slightly spread, head and
    waist at zero. The pelvis is found by iterating pelvis += com_target - com(pelvis) with the legs re-solved.
    """
    if not (np.isfinite(com_height) and np.isfinite(step_width)):
        raise ValueError(f"com_height, step_width: must be finite, got {com_height}, {step_width}")
    if step_width < 0 or step_width > 4 * HIP_Y:
        raise ValueError(f"step_width: {step_width} m is outside [0, {4 * HIP_Y:.3f}] m")
    joints = np.zeros(N_JOINTS)
    joints[JOINT_NAMES.index("RARM_X")] = -_ARM_SPREAD
    joints[JOINT_NAMES.index("LARM_X")] = _ARM_SPREAD
    eye = np.eye(3)
    soles = {"left": np.array([0.0, step_width / 2, 0.0]), "right": np.array([0.0, -step_width / 2, 0.0])}
    target = np.array([0.0, 0.0, com_height])
    pelvis = target.copy()
    for _ in range(100):
        for side, sole in soles.items():
            joints[list(LEGS[side])] = leg_ik(side, pelvis, eye, sole, eye)
        err = target - center_of_mass(joints, pelvis)
        if np.max(np.abs(err)) < 1e-12:
            break
        pelvis = pelvis + err
    else:
        raise ValueError(f"com_height: {com_height} m cannot be reached standing (CoM error {np.abs(err).max():.2e} m)")
    return joints, pelvis
