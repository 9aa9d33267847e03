from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class WalkRequest(_message.Message):
    __slots__ = ("steps", "step_length", "step_lengths", "step_width", "period", "com_height", "double_support", "swing_height", "dt", "turn", "method", "preview_s", "footsteps", "joints", "replan", "replan_t", "com", "com_vel", "world_params", "seed", "render", "episode_id")
    class WorldParamsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    STEPS_FIELD_NUMBER: _ClassVar[int]
    STEP_LENGTH_FIELD_NUMBER: _ClassVar[int]
    STEP_LENGTHS_FIELD_NUMBER: _ClassVar[int]
    STEP_WIDTH_FIELD_NUMBER: _ClassVar[int]
    PERIOD_FIELD_NUMBER: _ClassVar[int]
    COM_HEIGHT_FIELD_NUMBER: _ClassVar[int]
    DOUBLE_SUPPORT_FIELD_NUMBER: _ClassVar[int]
    SWING_HEIGHT_FIELD_NUMBER: _ClassVar[int]
    DT_FIELD_NUMBER: _ClassVar[int]
    TURN_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    PREVIEW_S_FIELD_NUMBER: _ClassVar[int]
    FOOTSTEPS_FIELD_NUMBER: _ClassVar[int]
    JOINTS_FIELD_NUMBER: _ClassVar[int]
    REPLAN_FIELD_NUMBER: _ClassVar[int]
    REPLAN_T_FIELD_NUMBER: _ClassVar[int]
    COM_FIELD_NUMBER: _ClassVar[int]
    COM_VEL_FIELD_NUMBER: _ClassVar[int]
    WORLD_PARAMS_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    RENDER_FIELD_NUMBER: _ClassVar[int]
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    steps: int
    step_length: float
    step_lengths: _containers.RepeatedScalarFieldContainer[float]
    step_width: float
    period: float
    com_height: float
    double_support: float
    swing_height: float
    dt: float
    turn: float
    method: str
    preview_s: float
    footsteps: _containers.RepeatedScalarFieldContainer[float]
    joints: bool
    replan: bool
    replan_t: float
    com: _containers.RepeatedScalarFieldContainer[float]
    com_vel: _containers.RepeatedScalarFieldContainer[float]
    world_params: _containers.ScalarMap[str, float]
    seed: int
    render: bool
    episode_id: str
    def __init__(self, steps: _Optional[int] = ..., step_length: _Optional[float] = ..., step_lengths: _Optional[_Iterable[float]] = ..., step_width: _Optional[float] = ..., period: _Optional[float] = ..., com_height: _Optional[float] = ..., double_support: _Optional[float] = ..., swing_height: _Optional[float] = ..., dt: _Optional[float] = ..., turn: _Optional[float] = ..., method: _Optional[str] = ..., preview_s: _Optional[float] = ..., footsteps: _Optional[_Iterable[float]] = ..., joints: _Optional[bool] = ..., replan: _Optional[bool] = ..., replan_t: _Optional[float] = ..., com: _Optional[_Iterable[float]] = ..., com_vel: _Optional[_Iterable[float]] = ..., world_params: _Optional[_Mapping[str, float]] = ..., seed: _Optional[int] = ..., render: _Optional[bool] = ..., episode_id: _Optional[str] = ...) -> None: ...

class GaitPlan(_message.Message):
    __slots__ = ("stamp_ns", "method", "dt", "samples", "t", "com", "com_vel", "zmp", "zmp_ref", "footsteps", "left_ankle", "right_ankle", "left_yaw", "right_yaw", "pelvis", "pelvis_yaw", "joints", "joint_names", "support", "warnings", "plan_s", "period", "double_support", "com_height", "posture", "torque", "frame_id")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    DT_FIELD_NUMBER: _ClassVar[int]
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    T_FIELD_NUMBER: _ClassVar[int]
    COM_FIELD_NUMBER: _ClassVar[int]
    COM_VEL_FIELD_NUMBER: _ClassVar[int]
    ZMP_FIELD_NUMBER: _ClassVar[int]
    ZMP_REF_FIELD_NUMBER: _ClassVar[int]
    FOOTSTEPS_FIELD_NUMBER: _ClassVar[int]
    LEFT_ANKLE_FIELD_NUMBER: _ClassVar[int]
    RIGHT_ANKLE_FIELD_NUMBER: _ClassVar[int]
    LEFT_YAW_FIELD_NUMBER: _ClassVar[int]
    RIGHT_YAW_FIELD_NUMBER: _ClassVar[int]
    PELVIS_FIELD_NUMBER: _ClassVar[int]
    PELVIS_YAW_FIELD_NUMBER: _ClassVar[int]
    JOINTS_FIELD_NUMBER: _ClassVar[int]
    JOINT_NAMES_FIELD_NUMBER: _ClassVar[int]
    SUPPORT_FIELD_NUMBER: _ClassVar[int]
    WARNINGS_FIELD_NUMBER: _ClassVar[int]
    PLAN_S_FIELD_NUMBER: _ClassVar[int]
    PERIOD_FIELD_NUMBER: _ClassVar[int]
    DOUBLE_SUPPORT_FIELD_NUMBER: _ClassVar[int]
    COM_HEIGHT_FIELD_NUMBER: _ClassVar[int]
    POSTURE_FIELD_NUMBER: _ClassVar[int]
    TORQUE_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    method: str
    dt: float
    samples: int
    t: _containers.RepeatedScalarFieldContainer[float]
    com: _containers.RepeatedScalarFieldContainer[float]
    com_vel: _containers.RepeatedScalarFieldContainer[float]
    zmp: _containers.RepeatedScalarFieldContainer[float]
    zmp_ref: _containers.RepeatedScalarFieldContainer[float]
    footsteps: _containers.RepeatedScalarFieldContainer[float]
    left_ankle: _containers.RepeatedScalarFieldContainer[float]
    right_ankle: _containers.RepeatedScalarFieldContainer[float]
    left_yaw: _containers.RepeatedScalarFieldContainer[float]
    right_yaw: _containers.RepeatedScalarFieldContainer[float]
    pelvis: _containers.RepeatedScalarFieldContainer[float]
    pelvis_yaw: _containers.RepeatedScalarFieldContainer[float]
    joints: _containers.RepeatedScalarFieldContainer[float]
    joint_names: _containers.RepeatedScalarFieldContainer[str]
    support: _containers.RepeatedScalarFieldContainer[int]
    warnings: _containers.RepeatedScalarFieldContainer[str]
    plan_s: float
    period: float
    double_support: float
    com_height: float
    posture: _containers.RepeatedScalarFieldContainer[float]
    torque: _containers.RepeatedScalarFieldContainer[float]
    frame_id: str
    def __init__(self, stamp_ns: _Optional[int] = ..., method: _Optional[str] = ..., dt: _Optional[float] = ..., samples: _Optional[int] = ..., t: _Optional[_Iterable[float]] = ..., com: _Optional[_Iterable[float]] = ..., com_vel: _Optional[_Iterable[float]] = ..., zmp: _Optional[_Iterable[float]] = ..., zmp_ref: _Optional[_Iterable[float]] = ..., footsteps: _Optional[_Iterable[float]] = ..., left_ankle: _Optional[_Iterable[float]] = ..., right_ankle: _Optional[_Iterable[float]] = ..., left_yaw: _Optional[_Iterable[float]] = ..., right_yaw: _Optional[_Iterable[float]] = ..., pelvis: _Optional[_Iterable[float]] = ..., pelvis_yaw: _Optional[_Iterable[float]] = ..., joints: _Optional[_Iterable[float]] = ..., joint_names: _Optional[_Iterable[str]] = ..., support: _Optional[_Iterable[int]] = ..., warnings: _Optional[_Iterable[str]] = ..., plan_s: _Optional[float] = ..., period: _Optional[float] = ..., double_support: _Optional[float] = ..., com_height: _Optional[float] = ..., posture: _Optional[_Iterable[float]] = ..., torque: _Optional[_Iterable[float]] = ..., frame_id: _Optional[str] = ...) -> None: ...

class WalkReport(_message.Message):
    __slots__ = ("stamp_ns", "episode_id", "worker", "fell", "steps_planned", "steps_walked", "speed", "speed_planned", "landing_error", "yaw_drift_deg", "cop_in_support", "zmp_rms", "sim_time_s", "wall_time_s", "world_params", "plan")
    class WorldParamsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    WORKER_FIELD_NUMBER: _ClassVar[int]
    FELL_FIELD_NUMBER: _ClassVar[int]
    STEPS_PLANNED_FIELD_NUMBER: _ClassVar[int]
    STEPS_WALKED_FIELD_NUMBER: _ClassVar[int]
    SPEED_FIELD_NUMBER: _ClassVar[int]
    SPEED_PLANNED_FIELD_NUMBER: _ClassVar[int]
    LANDING_ERROR_FIELD_NUMBER: _ClassVar[int]
    YAW_DRIFT_DEG_FIELD_NUMBER: _ClassVar[int]
    COP_IN_SUPPORT_FIELD_NUMBER: _ClassVar[int]
    ZMP_RMS_FIELD_NUMBER: _ClassVar[int]
    SIM_TIME_S_FIELD_NUMBER: _ClassVar[int]
    WALL_TIME_S_FIELD_NUMBER: _ClassVar[int]
    WORLD_PARAMS_FIELD_NUMBER: _ClassVar[int]
    PLAN_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    episode_id: str
    worker: str
    fell: bool
    steps_planned: int
    steps_walked: int
    speed: float
    speed_planned: float
    landing_error: float
    yaw_drift_deg: float
    cop_in_support: float
    zmp_rms: float
    sim_time_s: float
    wall_time_s: float
    world_params: _containers.ScalarMap[str, float]
    plan: GaitPlan
    def __init__(self, stamp_ns: _Optional[int] = ..., episode_id: _Optional[str] = ..., worker: _Optional[str] = ..., fell: _Optional[bool] = ..., steps_planned: _Optional[int] = ..., steps_walked: _Optional[int] = ..., speed: _Optional[float] = ..., speed_planned: _Optional[float] = ..., landing_error: _Optional[float] = ..., yaw_drift_deg: _Optional[float] = ..., cop_in_support: _Optional[float] = ..., zmp_rms: _Optional[float] = ..., sim_time_s: _Optional[float] = ..., wall_time_s: _Optional[float] = ..., world_params: _Optional[_Mapping[str, float]] = ..., plan: _Optional[_Union[GaitPlan, _Mapping]] = ...) -> None: ...
