from foxglove_schemas_protobuf import RawImage_pb2 as _RawImage_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Trajectory(_message.Message):
    __slots__ = ("joint_names", "dof", "dt_ns", "positions")
    JOINT_NAMES_FIELD_NUMBER: _ClassVar[int]
    DOF_FIELD_NUMBER: _ClassVar[int]
    DT_NS_FIELD_NUMBER: _ClassVar[int]
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    joint_names: _containers.RepeatedScalarFieldContainer[str]
    dof: int
    dt_ns: int
    positions: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, joint_names: _Optional[_Iterable[str]] = ..., dof: _Optional[int] = ..., dt_ns: _Optional[int] = ..., positions: _Optional[_Iterable[float]] = ...) -> None: ...

class RolloutRequest(_message.Message):
    __slots__ = ("world", "seed", "params", "trajectory", "render", "episode_id", "demonstration", "policy")
    class ParamsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    WORLD_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    PARAMS_FIELD_NUMBER: _ClassVar[int]
    TRAJECTORY_FIELD_NUMBER: _ClassVar[int]
    RENDER_FIELD_NUMBER: _ClassVar[int]
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    DEMONSTRATION_FIELD_NUMBER: _ClassVar[int]
    POLICY_FIELD_NUMBER: _ClassVar[int]
    world: str
    seed: int
    params: _containers.ScalarMap[str, float]
    trajectory: Trajectory
    render: bool
    episode_id: str
    demonstration: bool
    policy: NetworkPolicy
    def __init__(self, world: _Optional[str] = ..., seed: _Optional[int] = ..., params: _Optional[_Mapping[str, float]] = ..., trajectory: _Optional[_Union[Trajectory, _Mapping]] = ..., render: _Optional[bool] = ..., episode_id: _Optional[str] = ..., demonstration: _Optional[bool] = ..., policy: _Optional[_Union[NetworkPolicy, _Mapping]] = ...) -> None: ...

class Array(_message.Message):
    __slots__ = ("shape", "dtype", "data")
    SHAPE_FIELD_NUMBER: _ClassVar[int]
    DTYPE_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    shape: _containers.RepeatedScalarFieldContainer[int]
    dtype: str
    data: bytes
    def __init__(self, shape: _Optional[_Iterable[int]] = ..., dtype: _Optional[str] = ..., data: _Optional[bytes] = ...) -> None: ...

class Network(_message.Message):
    __slots__ = ("spec_json", "weights")
    class WeightsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: Array
        def __init__(self, key: _Optional[str] = ..., value: _Optional[_Union[Array, _Mapping]] = ...) -> None: ...
    SPEC_JSON_FIELD_NUMBER: _ClassVar[int]
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    spec_json: str
    weights: _containers.MessageMap[str, Array]
    def __init__(self, spec_json: _Optional[str] = ..., weights: _Optional[_Mapping[str, Array]] = ...) -> None: ...

class NetworkPolicy(_message.Message):
    __slots__ = ("low", "meta", "epsilon", "kappa", "segment_steps", "run_seed", "index", "observation", "repeat_mu", "max_repeat")
    LOW_FIELD_NUMBER: _ClassVar[int]
    META_FIELD_NUMBER: _ClassVar[int]
    EPSILON_FIELD_NUMBER: _ClassVar[int]
    KAPPA_FIELD_NUMBER: _ClassVar[int]
    SEGMENT_STEPS_FIELD_NUMBER: _ClassVar[int]
    RUN_SEED_FIELD_NUMBER: _ClassVar[int]
    INDEX_FIELD_NUMBER: _ClassVar[int]
    OBSERVATION_FIELD_NUMBER: _ClassVar[int]
    REPEAT_MU_FIELD_NUMBER: _ClassVar[int]
    MAX_REPEAT_FIELD_NUMBER: _ClassVar[int]
    low: _containers.RepeatedCompositeFieldContainer[Network]
    meta: Network
    epsilon: _containers.RepeatedScalarFieldContainer[float]
    kappa: float
    segment_steps: int
    run_seed: int
    index: int
    observation: str
    repeat_mu: float
    max_repeat: int
    def __init__(self, low: _Optional[_Iterable[_Union[Network, _Mapping]]] = ..., meta: _Optional[_Union[Network, _Mapping]] = ..., epsilon: _Optional[_Iterable[float]] = ..., kappa: _Optional[float] = ..., segment_steps: _Optional[int] = ..., run_seed: _Optional[int] = ..., index: _Optional[int] = ..., observation: _Optional[str] = ..., repeat_mu: _Optional[float] = ..., max_repeat: _Optional[int] = ...) -> None: ...

class Segment(_message.Message):
    __slots__ = ("goal", "flags", "observations", "actions", "pseudo_rewards", "success", "truncated", "rewards")
    GOAL_FIELD_NUMBER: _ClassVar[int]
    FLAGS_FIELD_NUMBER: _ClassVar[int]
    OBSERVATIONS_FIELD_NUMBER: _ClassVar[int]
    ACTIONS_FIELD_NUMBER: _ClassVar[int]
    PSEUDO_REWARDS_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_FIELD_NUMBER: _ClassVar[int]
    TRUNCATED_FIELD_NUMBER: _ClassVar[int]
    REWARDS_FIELD_NUMBER: _ClassVar[int]
    goal: int
    flags: _containers.RepeatedScalarFieldContainer[bool]
    observations: Array
    actions: _containers.RepeatedScalarFieldContainer[int]
    pseudo_rewards: _containers.RepeatedScalarFieldContainer[float]
    success: bool
    truncated: bool
    rewards: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, goal: _Optional[int] = ..., flags: _Optional[_Iterable[bool]] = ..., observations: _Optional[_Union[Array, _Mapping]] = ..., actions: _Optional[_Iterable[int]] = ..., pseudo_rewards: _Optional[_Iterable[float]] = ..., success: _Optional[bool] = ..., truncated: _Optional[bool] = ..., rewards: _Optional[_Iterable[float]] = ...) -> None: ...

class Series(_message.Message):
    __slots__ = ("shape", "values", "names")
    SHAPE_FIELD_NUMBER: _ClassVar[int]
    VALUES_FIELD_NUMBER: _ClassVar[int]
    NAMES_FIELD_NUMBER: _ClassVar[int]
    shape: _containers.RepeatedScalarFieldContainer[int]
    values: _containers.RepeatedScalarFieldContainer[float]
    names: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, shape: _Optional[_Iterable[int]] = ..., values: _Optional[_Iterable[float]] = ..., names: _Optional[_Iterable[str]] = ...) -> None: ...

class RolloutResult(_message.Message):
    __slots__ = ("episode_id", "world", "worker", "seed", "steps", "sim_time_ns", "wall_time_s", "rewards", "total_reward", "success", "metrics", "trajectory", "series", "segments", "subgoals")
    class MetricsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    class SeriesEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: Series
        def __init__(self, key: _Optional[str] = ..., value: _Optional[_Union[Series, _Mapping]] = ...) -> None: ...
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    WORLD_FIELD_NUMBER: _ClassVar[int]
    WORKER_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    SIM_TIME_NS_FIELD_NUMBER: _ClassVar[int]
    WALL_TIME_S_FIELD_NUMBER: _ClassVar[int]
    REWARDS_FIELD_NUMBER: _ClassVar[int]
    TOTAL_REWARD_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_FIELD_NUMBER: _ClassVar[int]
    METRICS_FIELD_NUMBER: _ClassVar[int]
    TRAJECTORY_FIELD_NUMBER: _ClassVar[int]
    SERIES_FIELD_NUMBER: _ClassVar[int]
    SEGMENTS_FIELD_NUMBER: _ClassVar[int]
    SUBGOALS_FIELD_NUMBER: _ClassVar[int]
    episode_id: str
    world: str
    worker: str
    seed: int
    steps: int
    sim_time_ns: int
    wall_time_s: float
    rewards: _containers.RepeatedScalarFieldContainer[float]
    total_reward: float
    success: bool
    metrics: _containers.ScalarMap[str, float]
    trajectory: Trajectory
    series: _containers.MessageMap[str, Series]
    segments: _containers.RepeatedCompositeFieldContainer[Segment]
    subgoals: _containers.RepeatedScalarFieldContainer[bool]
    def __init__(self, episode_id: _Optional[str] = ..., world: _Optional[str] = ..., worker: _Optional[str] = ..., seed: _Optional[int] = ..., steps: _Optional[int] = ..., sim_time_ns: _Optional[int] = ..., wall_time_s: _Optional[float] = ..., rewards: _Optional[_Iterable[float]] = ..., total_reward: _Optional[float] = ..., success: _Optional[bool] = ..., metrics: _Optional[_Mapping[str, float]] = ..., trajectory: _Optional[_Union[Trajectory, _Mapping]] = ..., series: _Optional[_Mapping[str, Series]] = ..., segments: _Optional[_Iterable[_Union[Segment, _Mapping]]] = ..., subgoals: _Optional[_Iterable[bool]] = ...) -> None: ...

class ResetRequest(_message.Message):
    __slots__ = ("world", "seed", "params")
    class ParamsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    WORLD_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    PARAMS_FIELD_NUMBER: _ClassVar[int]
    world: str
    seed: int
    params: _containers.ScalarMap[str, float]
    def __init__(self, world: _Optional[str] = ..., seed: _Optional[int] = ..., params: _Optional[_Mapping[str, float]] = ...) -> None: ...

class StepRequest(_message.Message):
    __slots__ = ("action",)
    ACTION_FIELD_NUMBER: _ClassVar[int]
    action: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, action: _Optional[_Iterable[float]] = ...) -> None: ...

class Tensor(_message.Message):
    __slots__ = ("shape", "values")
    SHAPE_FIELD_NUMBER: _ClassVar[int]
    VALUES_FIELD_NUMBER: _ClassVar[int]
    shape: _containers.RepeatedScalarFieldContainer[int]
    values: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, shape: _Optional[_Iterable[int]] = ..., values: _Optional[_Iterable[float]] = ...) -> None: ...

class StepResult(_message.Message):
    __slots__ = ("stamp_ns", "step", "reward", "reward_terms", "done", "observations", "images", "success")
    class RewardTermsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    class ObservationsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: Tensor
        def __init__(self, key: _Optional[str] = ..., value: _Optional[_Union[Tensor, _Mapping]] = ...) -> None: ...
    class ImagesEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: _RawImage_pb2.RawImage
        def __init__(self, key: _Optional[str] = ..., value: _Optional[_Union[_RawImage_pb2.RawImage, _Mapping]] = ...) -> None: ...
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    REWARD_FIELD_NUMBER: _ClassVar[int]
    REWARD_TERMS_FIELD_NUMBER: _ClassVar[int]
    DONE_FIELD_NUMBER: _ClassVar[int]
    OBSERVATIONS_FIELD_NUMBER: _ClassVar[int]
    IMAGES_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    step: int
    reward: float
    reward_terms: _containers.ScalarMap[str, float]
    done: bool
    observations: _containers.MessageMap[str, Tensor]
    images: _containers.MessageMap[str, _RawImage_pb2.RawImage]
    success: bool
    def __init__(self, stamp_ns: _Optional[int] = ..., step: _Optional[int] = ..., reward: _Optional[float] = ..., reward_terms: _Optional[_Mapping[str, float]] = ..., done: _Optional[bool] = ..., observations: _Optional[_Mapping[str, Tensor]] = ..., images: _Optional[_Mapping[str, _RawImage_pb2.RawImage]] = ..., success: _Optional[bool] = ...) -> None: ...

class ActionSpace(_message.Message):
    __slots__ = ("size", "names", "low", "high", "discrete", "labels")
    SIZE_FIELD_NUMBER: _ClassVar[int]
    NAMES_FIELD_NUMBER: _ClassVar[int]
    LOW_FIELD_NUMBER: _ClassVar[int]
    HIGH_FIELD_NUMBER: _ClassVar[int]
    DISCRETE_FIELD_NUMBER: _ClassVar[int]
    LABELS_FIELD_NUMBER: _ClassVar[int]
    size: int
    names: _containers.RepeatedScalarFieldContainer[str]
    low: _containers.RepeatedScalarFieldContainer[float]
    high: _containers.RepeatedScalarFieldContainer[float]
    discrete: int
    labels: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, size: _Optional[int] = ..., names: _Optional[_Iterable[str]] = ..., low: _Optional[_Iterable[float]] = ..., high: _Optional[_Iterable[float]] = ..., discrete: _Optional[int] = ..., labels: _Optional[_Iterable[str]] = ...) -> None: ...

class ObservationSpec(_message.Message):
    __slots__ = ("name", "shape", "image")
    NAME_FIELD_NUMBER: _ClassVar[int]
    SHAPE_FIELD_NUMBER: _ClassVar[int]
    IMAGE_FIELD_NUMBER: _ClassVar[int]
    name: str
    shape: _containers.RepeatedScalarFieldContainer[int]
    image: str
    def __init__(self, name: _Optional[str] = ..., shape: _Optional[_Iterable[int]] = ..., image: _Optional[str] = ...) -> None: ...

class WorldSpec(_message.Message):
    __slots__ = ("name", "control_dt_ns", "actions", "observations", "streams", "series", "metrics", "demonstration")
    NAME_FIELD_NUMBER: _ClassVar[int]
    CONTROL_DT_NS_FIELD_NUMBER: _ClassVar[int]
    ACTIONS_FIELD_NUMBER: _ClassVar[int]
    OBSERVATIONS_FIELD_NUMBER: _ClassVar[int]
    STREAMS_FIELD_NUMBER: _ClassVar[int]
    SERIES_FIELD_NUMBER: _ClassVar[int]
    METRICS_FIELD_NUMBER: _ClassVar[int]
    DEMONSTRATION_FIELD_NUMBER: _ClassVar[int]
    name: str
    control_dt_ns: int
    actions: ActionSpace
    observations: _containers.RepeatedCompositeFieldContainer[ObservationSpec]
    streams: _containers.RepeatedScalarFieldContainer[str]
    series: _containers.RepeatedScalarFieldContainer[str]
    metrics: _containers.RepeatedScalarFieldContainer[str]
    demonstration: bool
    def __init__(self, name: _Optional[str] = ..., control_dt_ns: _Optional[int] = ..., actions: _Optional[_Union[ActionSpace, _Mapping]] = ..., observations: _Optional[_Iterable[_Union[ObservationSpec, _Mapping]]] = ..., streams: _Optional[_Iterable[str]] = ..., series: _Optional[_Iterable[str]] = ..., metrics: _Optional[_Iterable[str]] = ..., demonstration: _Optional[bool] = ...) -> None: ...

class WorldInfo(_message.Message):
    __slots__ = ("worlds", "instance", "host", "specs")
    WORLDS_FIELD_NUMBER: _ClassVar[int]
    INSTANCE_FIELD_NUMBER: _ClassVar[int]
    HOST_FIELD_NUMBER: _ClassVar[int]
    SPECS_FIELD_NUMBER: _ClassVar[int]
    worlds: _containers.RepeatedScalarFieldContainer[str]
    instance: str
    host: str
    specs: _containers.RepeatedCompositeFieldContainer[WorldSpec]
    def __init__(self, worlds: _Optional[_Iterable[str]] = ..., instance: _Optional[str] = ..., host: _Optional[str] = ..., specs: _Optional[_Iterable[_Union[WorldSpec, _Mapping]]] = ...) -> None: ...

class MarkerSet(_message.Message):
    __slots__ = ("stamp_ns", "frame_id", "names", "positions", "visible")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    NAMES_FIELD_NUMBER: _ClassVar[int]
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    VISIBLE_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    frame_id: str
    names: _containers.RepeatedScalarFieldContainer[str]
    positions: _containers.RepeatedScalarFieldContainer[float]
    visible: _containers.RepeatedScalarFieldContainer[bool]
    def __init__(self, stamp_ns: _Optional[int] = ..., frame_id: _Optional[str] = ..., names: _Optional[_Iterable[str]] = ..., positions: _Optional[_Iterable[float]] = ..., visible: _Optional[_Iterable[bool]] = ...) -> None: ...

class TopologyState(_message.Message):
    __slots__ = ("stamp_ns", "names", "values", "reward")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    NAMES_FIELD_NUMBER: _ClassVar[int]
    VALUES_FIELD_NUMBER: _ClassVar[int]
    REWARD_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    names: _containers.RepeatedScalarFieldContainer[str]
    values: _containers.RepeatedScalarFieldContainer[float]
    reward: float
    def __init__(self, stamp_ns: _Optional[int] = ..., names: _Optional[_Iterable[str]] = ..., values: _Optional[_Iterable[float]] = ..., reward: _Optional[float] = ...) -> None: ...

class PointStamped(_message.Message):
    __slots__ = ("stamp_ns", "frame_id", "x", "y", "z", "valid")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    Z_FIELD_NUMBER: _ClassVar[int]
    VALID_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    frame_id: str
    x: float
    y: float
    z: float
    valid: bool
    def __init__(self, stamp_ns: _Optional[int] = ..., frame_id: _Optional[str] = ..., x: _Optional[float] = ..., y: _Optional[float] = ..., z: _Optional[float] = ..., valid: _Optional[bool] = ...) -> None: ...

class EpisodeSummary(_message.Message):
    __slots__ = ("stamp_ns", "episode_id", "world", "steps", "total_reward", "success", "wall_time_s")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    WORLD_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    TOTAL_REWARD_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_FIELD_NUMBER: _ClassVar[int]
    WALL_TIME_S_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    episode_id: str
    world: str
    steps: int
    total_reward: float
    success: bool
    wall_time_s: float
    def __init__(self, stamp_ns: _Optional[int] = ..., episode_id: _Optional[str] = ..., world: _Optional[str] = ..., steps: _Optional[int] = ..., total_reward: _Optional[float] = ..., success: _Optional[bool] = ..., wall_time_s: _Optional[float] = ...) -> None: ...

class InfoRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...
