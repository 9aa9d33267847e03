"""Rotations and rigid transforms between every Valet frame: float64, batched, one convention per name, errors not NaN.

Convention reference (read this first)
======================================

Every function takes and returns float64 numpy arrays, batched over any leading
dimensions ("..."). Angles are in radians unless ``degrees=True`` is passed.
Bad input raises :class:`TransformError` (a ``ValueError``); the frame tree
raises :class:`FrameTreeError` (a ``TransformError``).

==================  ============  ==========================================================
Representation      Layout        Meaning
==================  ============  ==========================================================
rotation matrix R   (..., 3, 3)   Active, column vectors: ``v_parent = R @ v_child``. The
                                  columns of R are the child's unit axes written in the
                                  parent frame (Rekleitis, slide 4). R^T R = I, det R = +1
                                  (slide 5); checked to ``ORTHO_TOL``.
elementary          (..., 3, 3)   ``rot_x(a) = [[1,0,0],[0,c,-s],[0,s,c]]`` etc. (slide 8);
                                  positive angle = counter-clockwise about the axis.
Euler (intrinsic)   (..., 3)      ``euler_to_matrix(a, "zyx", intrinsic=True)`` =
                                  ``Rz(a0) @ Ry(a1) @ Rx(a2)``: rotate about z, then about
                                  the *new* y, then the new x (slide 11).
fixed (extrinsic)   (..., 3)      ``euler_to_matrix(a, "xyz", intrinsic=False)`` =
                                  ``Rz(a2) @ Ry(a1) @ Rx(a0)``: rotate about the *fixed*
                                  x, then fixed y, then fixed z (slide 9). Same matrix as
                                  intrinsic "zyx" with the angles reversed (slide 11).
roll/pitch/yaw      (..., 3)      ``(roll, pitch, yaw)`` = fixed x-y-z = intrinsic z-y-x:
                                  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (slides 12-15, ROS).
Hamilton quaternion (..., 4)      ``(w, x, y, z)``, ``ij = k`` (classical, slide 19).
                                  ``q = (cos θ/2, sin θ/2 n)`` rotates by +θ about n;
                                  ``R(q) v = q v q*``; ``R(q ⊗ p) = R(q) R(p)``.
JPL quaternion      (..., 4)      ``(x, y, z, w)``, ``ij = -k`` (Breckenridge 1979; Trawny &
                                  Roumeliotis 2005). ``C(q) = (2w²-1) I - 2w [v×] + 2 v vᵀ``;
                                  ``C(q ⊗ p) = C(q) C(p)``. For the *same matrix*,
                                  ``q_jpl = (-x, -y, -z, w)`` of ``q_ham = (w, x, y, z)``:
                                  JPL ``(sin θ/2 n, cos θ/2)`` is the matrix of a rotation
                                  by -θ about n (a frame rotation by +θ, "passive").
rotation vector     (..., 3)      ``θ n`` (Rodrigues / exp map, slide 17). Outputs have
                                  θ in [0, π].
SE(3) transform T   (..., 4, 4)   ``[[R, t], [0, 0, 0, 1]]``, ``p_parent = R p_child + t``.
                                  ``T_ac = compose_transforms(T_ab, T_bc)`` (slide 6).
frame tree          4 x 4         ``FrameTree.lookup(target, source)`` returns T_target_source:
                                  it maps points in ``source`` to ``target`` (tf2).
==================  ============  ==========================================================

The argument ``seq`` is three axis letters (``"zyx"``, ``"xzx"``, ...; upper case is
accepted and means the same: case carries no meaning here, unlike scipy). Whether the
axes are moving (intrinsic, Euler angles) or fixed (extrinsic, fixed angles) is always
the separate, required keyword ``intrinsic``. The 12 sequences are the 6 Tait-Bryan
(``xyz xzy yxz yzx zxy zyx``) and 6 proper Euler (``xyx xzx yxy yzy zxz zyz``) ones
(slides 9 and 11: "there are 12 different combinations").

Output angle ranges of the inverse problem (slide 10)
-----------------------------------------------------
=================  ===============  ===============  ===============
sequence kind      first angle      middle angle     third angle
=================  ===============  ===============  ===============
Tait-Bryan         [-π, π]          [-π/2, π/2]      [-π, π]
proper Euler       [-π, π]          [0, π]           [-π, π]
=================  ===============  ===============  ===============

Gimbal lock (slide 16). The middle angle is at its singular value when it is ±π/2
(Tait-Bryan) or 0 / π (proper Euler): then only the sum or difference of the first and
third angles is defined. ``matrix_to_euler`` returns ``(angles, singular)``;
``singular`` is True where the middle angle lies within ``singular_tol`` (default
``GIMBAL_TOL = 1e-12`` rad) of a singular value. There the middle angle is snapped to
the singular value, the *third* angle (the last letter of ``seq``) is set to 0 and the
first angle carries the whole remaining rotation; that solution rebuilds R to within
``singular_tol`` (the dropped rotation is at most ``singular_tol`` rad). Everywhere
else the angles come from the atan2-based half-angle formulas of Bernardes & Viollet
(2022) — the method scipy uses — which rebuild R to machine precision even arbitrarily
close to the singularity (the first and third angles are then individually
ill-conditioned, ~1e-16/δ rad for a distance δ from lock, but their effect on R is not).

Quaternion sign (double cover): q and -q are the same rotation. Every quaternion this
package *produces from another representation* is canonical: scalar part ≥ 0, and if it
is exactly 0, the first non-zero of x, y, z is positive, read in that convention's own
components (the rule of scipy's ``as_quat(canonical=True)``). Products, inverses and
slerp are not re-signed (they keep continuity). Functions that interpret a quaternion
as a rotation require a unit norm to within ``UNIT_TOL`` (call :func:`quat_normalize`
first) and raise otherwise; compare quaternions up to sign, or compare rotations.

What is delegated to scipy, and what is written here
----------------------------------------------------
scipy.spatial.transform (1.17) is the reference for the Hamilton quaternion,
matrix, Euler and rotation-vector maps, and the test suite checks every function here
against it. It does not provide: the JPL convention; Euler inversion with an explicit
singular flag and a tolerance tight enough for 1e-12 round trips (scipy snaps at 1e-7
and only warns); orthonormality checks that raise; a frame tree; Umeyama alignment
with scale; pairwise batched slerp. Those are written here. Where both exist, the
faster one was measured with ``benchmarks/transforms.py`` (1e6 elements, same run):
on the reference machine the hand-written, cache-blocked numpy kernels of this package beat
scipy by 3-8x for Euler <-> matrix, matrix -> quaternion, quaternion products,
matrix -> rotation vector and point transforms (scipy validates matrices with a
LAPACK determinant per matrix and composes Euler angles one quaternion at a time), and
by 1.2-1.3x for quaternion -> matrix. Only ``rotvec_to_matrix`` (and ``so3_exp``,
``axis_angle_to_matrix`` on top of it) delegates to scipy, which measured faster
there. Projection onto SO(3) and Umeyama use numpy's batched SVD.

References: I. Rekleitis, "Coordinate Systems" (CS-417 slides); S. W. Shepperd,
"Quaternion from rotation matrix", J. Guidance & Control 1(3), 1978; E. Bernardes and
S. Viollet, "Quaternion to Euler angles conversion: a direct, general and
computationally efficient method", PLoS ONE 17(11), 2022; N. Trawny and S. I.
Roumeliotis, "Indirect Kalman Filter for 3D Attitude Estimation", Tech. Rep.
2005-002, Univ. of Minnesota, 2005; W. G. Breckenridge, "Quaternions - Proposed
Standard Conventions", JPL IOM 343-79-1199, 1979; S. Umeyama, "Least-squares
estimation of transformation parameters between two point patterns", IEEE TPAMI
13(4), 1991; K. Shoemake, "Animating rotation with quaternion curves", SIGGRAPH 1985.

Modules (every public name is importable from ``common.transforms`` itself)
---------------------------------------------------------------------------
``conventions`` tolerances, ``SEQUENCES``, ``Convention``, :class:`TransformError`;
``rotations`` rotation matrices; ``quaternions``; ``euler`` Euler / fixed angles and
roll/pitch/yaw; ``rotvec`` axis-angle, rotation vectors, exp / log; ``se3`` rigid
transforms; ``frames`` :class:`FrameTree`; ``alignment`` :func:`umeyama`; ``_kernels``
the private input checks, symbolic elementary products and cache-blocked loops they share.
"""

from __future__ import annotations

from .alignment import umeyama
from .conventions import GIMBAL_TOL, ORTHO_TOL, SEQUENCES, UNIT_TOL, Convention, TransformError
from .euler import (
    euler_to_matrix,
    euler_to_quat,
    matrix_to_euler,
    matrix_to_rpy,
    quat_to_euler,
    quat_to_rpy,
    rpy_to_matrix,
    rpy_to_quat,
)
from .frames import FrameEdge, FrameTree, FrameTreeError
from .quaternions import (
    hamilton_to_jpl,
    jpl_to_hamilton,
    matrix_to_quat,
    quat_angle_between,
    quat_canonical,
    quat_conjugate,
    quat_identity,
    quat_inverse,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_slerp,
    quat_to_matrix,
)
from .rotations import (
    is_rotation_matrix,
    project_to_so3,
    rot_x,
    rot_y,
    rot_z,
    rotate_vectors,
    skew,
    validate_rotation_matrix,
    vee,
)
from .rotvec import (
    angle_between,
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_rotvec,
    quat_to_rotvec,
    rotation_angle,
    rotvec_to_matrix,
    rotvec_to_quat,
    so3_exp,
    so3_log,
)
from .se3 import (
    compose_transforms,
    interpolate_transforms,
    invert_transform,
    make_transform,
    pose_to_transform,
    split_transform,
    transform_points,
    transform_to_pose,
    validate_transform,
)

# Convention is importable for type hints but, as before the split, not in __all__.
__all__ = [
    "GIMBAL_TOL",
    "ORTHO_TOL",
    "UNIT_TOL",
    "SEQUENCES",
    "TransformError",
    "FrameTreeError",
    # rotation matrices
    "is_rotation_matrix",
    "validate_rotation_matrix",
    "rot_x",
    "rot_y",
    "rot_z",
    "project_to_so3",
    "skew",
    "vee",
    "rotate_vectors",
    # Euler / fixed angles
    "euler_to_matrix",
    "matrix_to_euler",
    "euler_to_quat",
    "quat_to_euler",
    "rpy_to_matrix",
    "matrix_to_rpy",
    "rpy_to_quat",
    "quat_to_rpy",
    # axis-angle, rotation vectors, exp / log
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "rotvec_to_quat",
    "quat_to_rotvec",
    "rotvec_to_matrix",
    "matrix_to_rotvec",
    "so3_exp",
    "so3_log",
    "rotation_angle",
    "angle_between",
    # quaternions
    "quat_identity",
    "quat_multiply",
    "quat_conjugate",
    "quat_inverse",
    "quat_normalize",
    "quat_canonical",
    "quat_rotate",
    "quat_to_matrix",
    "matrix_to_quat",
    "quat_slerp",
    "quat_angle_between",
    "hamilton_to_jpl",
    "jpl_to_hamilton",
    # SE(3)
    "make_transform",
    "validate_transform",
    "split_transform",
    "compose_transforms",
    "invert_transform",
    "transform_points",
    "interpolate_transforms",
    "pose_to_transform",
    "transform_to_pose",
    # frame tree, alignment
    "FrameEdge",
    "FrameTree",
    "umeyama",
]
