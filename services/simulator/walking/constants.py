"""Walking world constants: every MJCF name, the sole-corner and side orders.

Nothing else in the world spells an MJCF name; code reaches model elements through these
constants (Playground's `<robot>_constants.py`). Bodies, joints and actuators take the link
names of ``common.biped.LINKS`` (the BODY is the pelvis, on the free joint ``ROOT_JOINT``).
World frame: z up, the floor is the plane z = 0, the robot starts at the origin facing +x.
"""

from __future__ import annotations

from common import biped

FLOOR = "floor"
"""the ground plane geom"""
ROOT_JOINT = "root"
"""the BODY's free joint"""
BASE = biped.LINKS[0].name
"""the floating base body (the pelvis)"""
SIDES = ("left", "right")
"""feet in this order everywhere (left first)"""
CORNERS = ("front_left", "front_right", "rear_left", "rear_right")
"""sole corners in this order everywhere: (+x, +y), (+x, -y), (-x, +y), (-x, -y) of the sole frame"""
CORNER_SIGNS = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))
"""(x, y) signs of each corner (CORNERS order) from the sole centre"""
FOOT_FORCE_NAMES = tuple(f"{side}/{corner}" for side in SIDES for corner in CORNERS)
"""the 8 corner forces in foot_forces order (left FL, FR, RL, RR, then right)"""
IMU_SITE = "imu"
"""the IMU on the BODY (its frame is the BODY frame)"""
GYRO = "gyro"
ACCELEROMETER = "accelerometer"
IMU_QUAT = "imu_quat"
"""framequat of the IMU site (world orientation, wxyz)"""
COM_SENSOR = "com"
"""subtreecom of the BODY: the whole-body centre of mass"""
COM_VEL_SENSOR = "com_vel"
"""subtreelinvel of the BODY: the whole-body centre-of-mass velocity"""


def body(link_name: str) -> str:
    """The body of link `link_name` (a common.biped link name)."""
    return link_name


def joint(link_name: str) -> str:
    """The hinge joint at link `link_name`'s origin."""
    return link_name


def actuator(link_name: str) -> str:
    """The position servo of joint `link_name`."""
    return link_name


def visual_geom(link_name: str) -> str:
    """The box drawn for a link (no collisions; the foot links' box is the sole instead)."""
    return f"{link_name}_visual"


def sole_geom(side: str) -> str:
    """The sole box of foot `side` (the only robot geom that collides, with the floor alone)."""
    return f"{side}_sole"


def sole_site(side: str) -> str:
    """The centre of foot `side`'s sole underside (biped.sole_pose's point)."""
    return f"{side}_sole"


def corner_site(side: str, corner: str) -> str:
    """A touch zone centred on one corner of a sole's underside."""
    return f"{side}_{corner}"


def touch_sensor(side: str, corner: str) -> str:
    return f"{side}_{corner}_touch"
