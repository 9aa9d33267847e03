"""Whole-body inverse kinematics and dynamics of a gait plan: pelvis yaw, sole poses and the planned CoM in, the 21
joint angles and the pelvis position out; the posture's joint torques and the servo targets that deliver them out,
vectorised over samples.

Legs: common.biped.leg_ik (Kajita's textbook closed form). The pelvis is not put on the planned CoM (a measured
fact: the legs are 1.16 of 2.78 kg and a robot so planned fell on step 2); it is solved so that
common.biped.center_of_mass of the full joint vector equals the planned CoM, by iterating
pelvis += com_plan - com_fk with the legs re-solved (a contraction: moving the pelvis moves the CoM by less).

Servo feed-forward: a position servo gives torque SERVO_KP (target - angle), so a servo commanded the planned angle
sags by torque / SERVO_KP under load: on the 8 perturbed worlds of `valet walk --runs 8 --steps 20` (run in-process,
same plan and worlds) the bare posture measured medians of +13.5% speed, 72 mm landing error, 72% CoP in the sole
and 88 mm ZMP RMS, the servo targets +1.0%, 5.1 mm, 100% and 10.0 mm (`valet walk`). `joint_torques` is the inverse
dynamics of the planned motion (MuJoCo mj_inverse on the walking world's own model of common.biped: gravity,
inertia, the rotors' armature, the joints' damping) with the ground's wrench split between the soles by the
planned load, and `servo_targets` adds torque / SERVO_KP to the posture.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from common import biped
from common.biped import leg_ik  # noqa: F401  (re-exported: the gait planner's leg IK)
from services.simulator.walking import constants as world_names
from services.simulator.walking import model as world_model

_STAND_JOINTS, _STAND_PELVIS = biped.standing_pose()
_LEFT, _RIGHT = list(biped.LEGS["left"]), list(biped.LEGS["right"])
_LEG_LINKS = {side: [biped.LINKS[i + 1] for i in biped.LEGS[side]] for side in ("left", "right")}
_LEG_MASS = sum(lk.mass for lk in _LEG_LINKS["left"]) + sum(lk.mass for lk in _LEG_LINKS["right"])


def _upper_body() -> tuple[float, NDArray[np.float64]]:
    """(mass, CoM in the BODY frame) of everything but the legs, at the standing pose's arm, head, waist joints."""
    pos, rot = biped.forward_kinematics(_STAND_JOINTS)
    leg_ids = {lk.id for side in _LEG_LINKS.values() for lk in side}
    m, c = 0.0, np.zeros(3)
    for lk in biped.LINKS:
        if lk.id not in leg_ids:
            m += lk.mass
            c += lk.mass * (pos[lk.id - 1] + rot[lk.id - 1] @ np.asarray(lk.com))
    return m, c / m


_UPPER_MASS, _UPPER_COM = _upper_body()


def _rotate(axis: str, q: NDArray, v: NDArray) -> NDArray:
    """Rotation about one frame axis by angles q (N,) applied to vectors v (N, 3), elementwise (no 3x3 products)."""
    i = biped.AXES[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(q), np.sin(q)
    out = np.empty_like(v)
    out[:, i] = v[:, i]
    out[:, j] = c * v[:, j] - s * v[:, k]
    out[:, k] = s * v[:, j] + c * v[:, k]
    return out


def fast_center_of_mass(joints: NDArray, pelvis_pos: NDArray, pelvis_yaw: NDArray) -> NDArray[np.float64]:
    """(N, 3) whole-body CoM, equal to common.biped.center_of_mass for an upright pelvis turned by pelvis_yaw and
    the standing pose's arms, head and waist (the rigid upper body is one point mass): each leg's rotation is
    carried down the chain link by link as three (N, 3) columns, one elementwise axis rotation per link (linear in
    the chain, where re-rotating every vector through the whole chain was quadratic), avoiding batched 3 x 3
    products (the general FK's cost; `python benchmarks/gait.py --stages` times this and the full plan)."""
    n = pelvis_pos.shape[0]
    yaw = np.broadcast_to(np.asarray(pelvis_yaw, dtype=np.float64), (n,))
    total = _UPPER_MASS * (pelvis_pos + _rotate("z", yaw, np.broadcast_to(_UPPER_COM, (n, 3))))
    cy, sy = np.cos(yaw), np.sin(yaw)
    zero = np.zeros(n)
    base = (np.stack([cy, sy, zero], 1), np.stack([-sy, cy, zero], 1), np.broadcast_to([0.0, 0.0, 1.0], (n, 3)))
    for side, idx in (("left", _LEFT), ("right", _RIGHT)):
        cols = list(base)  # the chain's rotation so far, by column
        pos = pelvis_pos
        for lk, i in zip(_LEG_LINKS[side], idx):
            pos = pos + _times(cols, lk.offset, n)
            a = biped.AXES[lk.axis]
            j, k = (a + 1) % 3, (a + 2) % 3
            q = joints[:, i, None]
            c, s = np.cos(q), np.sin(q)
            cols[j], cols[k] = c * cols[j] + s * cols[k], c * cols[k] - s * cols[j]  # R <- R Rot(axis, q)
            total = total + lk.mass * (pos + _times(cols, lk.com, n))
    return total / biped.TOTAL_MASS


def _times(cols: list, v: tuple, n: int) -> NDArray:
    """R v for R given by its columns (N, 3) each and a constant v (3,), skipping v's zero entries."""
    out = None
    for col, x in zip(cols, v):
        if x:
            out = col * x if out is None else out + col * x
    return np.zeros((n, 3)) if out is None else out


def yaw_rotation(yaw: ArrayLike) -> NDArray[np.float64]:
    """(..., 3, 3) rotations about z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    r = np.zeros(yaw.shape + (3, 3))
    r[..., 0, 0], r[..., 0, 1], r[..., 1, 0], r[..., 1, 1], r[..., 2, 2] = c, -s, s, c, 1.0
    return r


def solve_legs(pelvis_pos: ArrayLike, pelvis_yaw: ArrayLike, left_sole: ArrayLike, left_yaw: ArrayLike,
               right_sole: ArrayLike, right_yaw: ArrayLike) -> NDArray[np.float64]:
    """(N, 21) joints: both legs by IK (soles flat, at the given yaw), torso upright at pelvis_yaw, the arms as in
    common.biped.standing_pose, head and waist at zero."""
    pp = np.asarray(pelvis_pos, dtype=np.float64)
    q = np.broadcast_to(_STAND_JOINTS, pp.shape[:-1] + (biped.N_JOINTS,)).copy()
    pr = yaw_rotation(pelvis_yaw)
    q[..., _LEFT] = leg_ik("left", pp, pr, left_sole, yaw_rotation(left_yaw))
    q[..., _RIGHT] = leg_ik("right", pp, pr, right_sole, yaw_rotation(right_yaw))
    return q


def _standing_jacobian() -> NDArray[np.float64]:
    """d com / d pelvis at the standing pose with the soles fixed, by central differences."""
    w = 0.074

    def com_of(pel: NDArray) -> NDArray:
        q = solve_legs(pel[None], np.zeros(1), [[0.0, w / 2, 0.0]], np.zeros(1), [[0.0, -w / 2, 0.0]], np.zeros(1))
        return fast_center_of_mass(q, pel[None], np.zeros(1))[0]

    h = 1e-6
    return np.stack([(com_of(_STAND_PELVIS + e * h) - com_of(_STAND_PELVIS - e * h)) / (2 * h) for e in np.eye(3)], 1)


def com_correction(com: ArrayLike, pelvis_yaw: ArrayLike, left_sole: ArrayLike, left_yaw: ArrayLike,
                   right_sole: ArrayLike, right_yaw: ArrayLike, *, tol: float = 1e-7,
                   max_iter: int = 60) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(joints (N, 21), pelvis_pos (N, 3)) such that the whole-body CoM equals com (N, 3) to within tol metres
    (every sample, every axis). Raises ValueError if it does not converge (a pose out of the legs' reach)."""
    com = np.asarray(com, dtype=np.float64)
    pr = yaw_rotation(pelvis_yaw)
    # start from the standing pose's pelvis-to-CoM offset, turned with the pelvis
    pelvis = com + pr @ (_STAND_PELVIS - biped.center_of_mass(_STAND_JOINTS, _STAND_PELVIS))
    yaw = np.broadcast_to(np.asarray(pelvis_yaw, dtype=np.float64), com.shape[:-1])
    for _ in range(max_iter):
        q = solve_legs(pelvis, yaw, left_sole, left_yaw, right_sole, right_yaw)
        err = com - fast_center_of_mass(q, pelvis, yaw)
        worst = float(np.max(np.abs(err)))
        if worst < tol:
            return q, pelvis
        # pelvis += J^-1 (com_plan - com_fk), J the standing pose's d com / d pelvis (feet fixed, about 0.8 I):
        # a Newton-like step (it converges in fewer iterations than the plain pelvis += error)
        pelvis = pelvis + np.einsum("nij,nj->ni", pr, (np.einsum("nji,nj->ni", pr, err)) @ _J_INV.T)
    raise ValueError(f"com: whole-body CoM correction did not converge (error {worst:.2e} m after {max_iter} "
                     "iterations)")


_J_INV = np.linalg.inv(_standing_jacobian())


# --- inverse dynamics and the servo feed-forward ---------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def _dynamics() -> tuple[mujoco.MjModel, NDArray[np.int64], NDArray[np.int64], tuple[int, int]]:
    """(model, joint qpos addresses, joint dof addresses, (left, right) sole site ids): the walking world's nominal
    model (walking.model.ModelConfig defaults: the servo constants of common.biped) with contacts off, so that
    mj_inverse gives the whole generalised force the motion needs and the ground's share is solved here."""
    m = mujoco.MjModel.from_xml_string(world_model.mjcf(world_model.ModelConfig()))
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    qadr = np.array([m.joint(world_names.joint(n)).qposadr[0] for n in biped.JOINT_NAMES])
    dadr = np.array([m.joint(world_names.joint(n)).dofadr[0] for n in biped.JOINT_NAMES])
    sites = (int(m.site(world_names.sole_site("left")).id), int(m.site(world_names.sole_site("right")).id))
    return m, qadr, dadr, sites


def joint_torques(joints: ArrayLike, pelvis_pos: ArrayLike, pelvis_yaw: ArrayLike, left_load: ArrayLike,
                  dt: float) -> NDArray[np.float64]:
    """(N, 21) joint torques (newton metres, JOINT_NAMES order) that carry out the sampled motion: joints (N, 21),
    the upright pelvis at pelvis_pos (N, 3) turned by pelvis_yaw (N,), samples dt seconds apart, both soles the
    only contacts.

    Velocities and accelerations are finite differences of the samples (central; one-sided at the ends).
    mj_inverse gives the generalised force f of the motion; the free joint's six rows of f must come from the
    soles' wrenches w (at each sole centre), J_base^T w = f_base. Each sole's wrench is weighted by its share of
    the load (left_load (N,) in [0, 1], the right sole carrying the rest): w minimises sum_s |w_s|^2 / load_s, so a
    sole with no load carries none (a load-weighted least-norm split); the joint torques are f_joints - J_joints^T w.
    """
    m, qadr, dadr, sites = _dynamics()
    q = np.asarray(joints, dtype=np.float64)
    pp = np.asarray(pelvis_pos, dtype=np.float64)
    n = q.shape[0]
    yaw = np.unwrap(np.broadcast_to(np.asarray(pelvis_yaw, dtype=np.float64), (n,)))
    load = np.clip(np.broadcast_to(np.asarray(left_load, dtype=np.float64), (n,)), 0.0, 1.0)
    qpos = np.zeros((n, m.nq))
    qpos[:, 0:3] = pp
    qpos[:, 3], qpos[:, 6] = np.cos(yaw / 2), np.sin(yaw / 2)
    qpos[:, qadr] = q
    # free joint velocity: world linear, body angular (an upright pelvis turns about z only)
    pos = np.zeros((n, m.nv))
    pos[:, 0:3], pos[:, 5], pos[:, dadr] = pp, yaw, q
    if n > 1:
        half = np.diff(pos, axis=0) / dt
        qvel = np.concatenate([half[:1], (half[1:] + half[:-1]) / 2, half[-1:]])
        acc = np.diff(half, axis=0) / dt
        qacc = np.concatenate([acc[:1], acc, acc[-1:]]) if acc.shape[0] else np.zeros((n, m.nv))
    else:
        qvel = qacc = np.zeros((n, m.nv))
    d = mujoco.MjData(m)
    force = np.empty((n, m.nv))
    jac = np.zeros((n, 12, m.nv))
    # the per-sample loop with everything bound once: MjData's arrays, the functions, the Jacobian rows as views
    # (a few per cent faster than a lookup and slice per call in development runs; mj_inverse itself is most of
    # what is left)
    d_qpos, d_qvel, d_qacc, d_force = d.qpos, d.qvel, d.qacc, d.qfrc_inverse
    inverse, jac_site, copyto = mujoco.mj_inverse, mujoco.mj_jacSite, np.copyto
    (left, right) = sites
    for k in range(n):
        copyto(d_qpos, qpos[k])
        copyto(d_qvel, qvel[k])
        copyto(d_qacc, qacc[k])
        inverse(m, d)
        copyto(force[k], d_force)
        jk = jac[k]
        jac_site(m, d, jk[0:3], jk[3:6], left)
        jac_site(m, d, jk[6:9], jk[9:12], right)
    base = jac[:, :, :6].transpose(0, 2, 1)  # (N, 6, 12): J_base^T
    weight = np.repeat(np.stack([load, 1.0 - load], 1), 6, axis=1)  # (N, 12)
    weighted = base * weight[:, None, :]
    lam = np.linalg.solve(weighted @ base.transpose(0, 2, 1), force[:, :6, None])
    wrench = (weighted.transpose(0, 2, 1) @ lam)[..., 0]  # (N, 12)
    return force[:, dadr] - np.einsum("nwj,nw->nj", jac[:, :, dadr], wrench)


def servo_targets(joints: ArrayLike, torques: ArrayLike, gain: ArrayLike = 1.0) -> NDArray[np.float64]:
    """(N, 21) servo targets joints + gain x torque / SERVO_KP, the torque clipped to +-SERVO_TORQUE (beyond it the
    servo saturates whatever the target: the default 20-step walk's swing hip pitch asks up to 5.69 N m, the damping
    of its peak joint speed most of it); gain (N,) or a scalar in [0, 1] fades the feed-forward in."""
    tau = np.clip(np.asarray(torques, dtype=np.float64), -biped.SERVO_TORQUE, biped.SERVO_TORQUE)
    g = np.asarray(gain, dtype=np.float64)
    return np.asarray(joints, dtype=np.float64) + (g[:, None] if g.ndim else g) * tau / biped.SERVO_KP
