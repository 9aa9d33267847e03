from common.messages import sim_pb2 as _sim_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class PolicyTrainRequest(_message.Message):
    __slots__ = ("run", "algorithm", "space", "reward", "budget", "seed", "workers", "target_posture_deg", "demo_postures_deg", "latent_dim", "population", "elites", "init_std", "resume", "target_reward", "wait")
    RUN_FIELD_NUMBER: _ClassVar[int]
    ALGORITHM_FIELD_NUMBER: _ClassVar[int]
    SPACE_FIELD_NUMBER: _ClassVar[int]
    REWARD_FIELD_NUMBER: _ClassVar[int]
    BUDGET_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    WORKERS_FIELD_NUMBER: _ClassVar[int]
    TARGET_POSTURE_DEG_FIELD_NUMBER: _ClassVar[int]
    DEMO_POSTURES_DEG_FIELD_NUMBER: _ClassVar[int]
    LATENT_DIM_FIELD_NUMBER: _ClassVar[int]
    POPULATION_FIELD_NUMBER: _ClassVar[int]
    ELITES_FIELD_NUMBER: _ClassVar[int]
    INIT_STD_FIELD_NUMBER: _ClassVar[int]
    RESUME_FIELD_NUMBER: _ClassVar[int]
    TARGET_REWARD_FIELD_NUMBER: _ClassVar[int]
    WAIT_FIELD_NUMBER: _ClassVar[int]
    run: str
    algorithm: str
    space: str
    reward: str
    budget: int
    seed: int
    workers: int
    target_posture_deg: float
    demo_postures_deg: _containers.RepeatedScalarFieldContainer[float]
    latent_dim: int
    population: int
    elites: int
    init_std: float
    resume: bool
    target_reward: float
    wait: bool
    def __init__(self, run: _Optional[str] = ..., algorithm: _Optional[str] = ..., space: _Optional[str] = ..., reward: _Optional[str] = ..., budget: _Optional[int] = ..., seed: _Optional[int] = ..., workers: _Optional[int] = ..., target_posture_deg: _Optional[float] = ..., demo_postures_deg: _Optional[_Iterable[float]] = ..., latent_dim: _Optional[int] = ..., population: _Optional[int] = ..., elites: _Optional[int] = ..., init_std: _Optional[float] = ..., resume: _Optional[bool] = ..., target_reward: _Optional[float] = ..., wait: _Optional[bool] = ...) -> None: ...

class PolicyTrainReply(_message.Message):
    __slots__ = ("run", "resumed", "iteration", "iterations", "checkpoint", "parameters")
    RUN_FIELD_NUMBER: _ClassVar[int]
    RESUMED_FIELD_NUMBER: _ClassVar[int]
    ITERATION_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    CHECKPOINT_FIELD_NUMBER: _ClassVar[int]
    PARAMETERS_FIELD_NUMBER: _ClassVar[int]
    run: str
    resumed: bool
    iteration: int
    iterations: int
    checkpoint: str
    parameters: int
    def __init__(self, run: _Optional[str] = ..., resumed: _Optional[bool] = ..., iteration: _Optional[int] = ..., iterations: _Optional[int] = ..., checkpoint: _Optional[str] = ..., parameters: _Optional[int] = ...) -> None: ...

class LearnerStatusRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class LearnerStatus(_message.Message):
    __slots__ = ("run", "state", "error", "iteration", "iterations", "rollouts", "best_reward", "algorithm", "space", "reward")
    RUN_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    ITERATION_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    ROLLOUTS_FIELD_NUMBER: _ClassVar[int]
    BEST_REWARD_FIELD_NUMBER: _ClassVar[int]
    ALGORITHM_FIELD_NUMBER: _ClassVar[int]
    SPACE_FIELD_NUMBER: _ClassVar[int]
    REWARD_FIELD_NUMBER: _ClassVar[int]
    run: str
    state: str
    error: str
    iteration: int
    iterations: int
    rollouts: int
    best_reward: float
    algorithm: str
    space: str
    reward: str
    def __init__(self, run: _Optional[str] = ..., state: _Optional[str] = ..., error: _Optional[str] = ..., iteration: _Optional[int] = ..., iterations: _Optional[int] = ..., rollouts: _Optional[int] = ..., best_reward: _Optional[float] = ..., algorithm: _Optional[str] = ..., space: _Optional[str] = ..., reward: _Optional[str] = ...) -> None: ...

class LearningProgress(_message.Message):
    __slots__ = ("stamp_ns", "run", "iteration", "iterations", "rollouts", "reward_mean", "reward_best", "reward_elite", "best_so_far", "rollouts_per_s", "resent", "algorithm", "space", "reward")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    RUN_FIELD_NUMBER: _ClassVar[int]
    ITERATION_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    ROLLOUTS_FIELD_NUMBER: _ClassVar[int]
    REWARD_MEAN_FIELD_NUMBER: _ClassVar[int]
    REWARD_BEST_FIELD_NUMBER: _ClassVar[int]
    REWARD_ELITE_FIELD_NUMBER: _ClassVar[int]
    BEST_SO_FAR_FIELD_NUMBER: _ClassVar[int]
    ROLLOUTS_PER_S_FIELD_NUMBER: _ClassVar[int]
    RESENT_FIELD_NUMBER: _ClassVar[int]
    ALGORITHM_FIELD_NUMBER: _ClassVar[int]
    SPACE_FIELD_NUMBER: _ClassVar[int]
    REWARD_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    run: str
    iteration: int
    iterations: int
    rollouts: int
    reward_mean: float
    reward_best: float
    reward_elite: float
    best_so_far: float
    rollouts_per_s: float
    resent: int
    algorithm: str
    space: str
    reward: str
    def __init__(self, stamp_ns: _Optional[int] = ..., run: _Optional[str] = ..., iteration: _Optional[int] = ..., iterations: _Optional[int] = ..., rollouts: _Optional[int] = ..., reward_mean: _Optional[float] = ..., reward_best: _Optional[float] = ..., reward_elite: _Optional[float] = ..., best_so_far: _Optional[float] = ..., rollouts_per_s: _Optional[float] = ..., resent: _Optional[int] = ..., algorithm: _Optional[str] = ..., space: _Optional[str] = ..., reward: _Optional[str] = ...) -> None: ...

class LearnedPolicy(_message.Message):
    __slots__ = ("stamp_ns", "run", "algorithm", "space", "reward", "best_reward", "rollouts", "iterations", "parameters", "dims", "basis", "trajectory", "target_posture_deg", "model")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    RUN_FIELD_NUMBER: _ClassVar[int]
    ALGORITHM_FIELD_NUMBER: _ClassVar[int]
    SPACE_FIELD_NUMBER: _ClassVar[int]
    REWARD_FIELD_NUMBER: _ClassVar[int]
    BEST_REWARD_FIELD_NUMBER: _ClassVar[int]
    ROLLOUTS_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    PARAMETERS_FIELD_NUMBER: _ClassVar[int]
    DIMS_FIELD_NUMBER: _ClassVar[int]
    BASIS_FIELD_NUMBER: _ClassVar[int]
    TRAJECTORY_FIELD_NUMBER: _ClassVar[int]
    TARGET_POSTURE_DEG_FIELD_NUMBER: _ClassVar[int]
    MODEL_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    run: str
    algorithm: str
    space: str
    reward: str
    best_reward: float
    rollouts: int
    iterations: int
    parameters: _containers.RepeatedScalarFieldContainer[float]
    dims: int
    basis: int
    trajectory: _sim_pb2.Trajectory
    target_posture_deg: float
    model: str
    def __init__(self, stamp_ns: _Optional[int] = ..., run: _Optional[str] = ..., algorithm: _Optional[str] = ..., space: _Optional[str] = ..., reward: _Optional[str] = ..., best_reward: _Optional[float] = ..., rollouts: _Optional[int] = ..., iterations: _Optional[int] = ..., parameters: _Optional[_Iterable[float]] = ..., dims: _Optional[int] = ..., basis: _Optional[int] = ..., trajectory: _Optional[_Union[_sim_pb2.Trajectory, _Mapping]] = ..., target_posture_deg: _Optional[float] = ..., model: _Optional[str] = ...) -> None: ...
