"""Names the package agrees on: the tolerances, the 12 axis sequences, the quaternion conventions, TransformError."""

from __future__ import annotations

from typing import Literal


Convention = Literal["hamilton", "jpl"]

#: Max |R Rᵀ - I| element (and max |r0 × r1 - r2|) accepted for a rotation matrix.
#: Loose enough for float32-sourced data; tighter drift is the caller's to project away.
ORTHO_TOL = 1e-6
#: Max | |q| - 1 | accepted for a quaternion that is interpreted as a rotation.
UNIT_TOL = 1e-6
#: Distance (rad) of the middle Euler angle from its gimbal-lock value below which
#: ``matrix_to_euler`` reports ``singular`` and sets the third angle to 0.
GIMBAL_TOL = 1e-12

#: The 12 sequences: 6 Tait-Bryan then 6 proper Euler (Rekleitis, slides 9 and 11).
SEQUENCES: tuple[str, ...] = (
    "xyz", "xzy", "yxz", "yzx", "zxy", "zyx",
    "xyx", "xzx", "yxy", "yzy", "zxz", "zyz",
)  # fmt: skip


class TransformError(ValueError):
    """Bad input to a transform function: wrong shape, not a rotation, unknown name."""
