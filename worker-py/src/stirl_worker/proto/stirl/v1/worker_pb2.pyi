from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class TaskKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TASK_KIND_UNSPECIFIED: _ClassVar[TaskKind]
    TASK_KIND_DESCRIBE: _ClassVar[TaskKind]
    TASK_KIND_COLLECT: _ClassVar[TaskKind]
    TASK_KIND_EVAL: _ClassVar[TaskKind]
    TASK_KIND_TRAJECTORIES: _ClassVar[TaskKind]
TASK_KIND_UNSPECIFIED: TaskKind
TASK_KIND_DESCRIBE: TaskKind
TASK_KIND_COLLECT: TaskKind
TASK_KIND_EVAL: TaskKind
TASK_KIND_TRAJECTORIES: TaskKind

class WorkerMessage(_message.Message):
    __slots__ = ("hello", "heartbeat", "env_description", "batch", "eval_result", "task_failed", "trajectory")
    HELLO_FIELD_NUMBER: _ClassVar[int]
    HEARTBEAT_FIELD_NUMBER: _ClassVar[int]
    ENV_DESCRIPTION_FIELD_NUMBER: _ClassVar[int]
    BATCH_FIELD_NUMBER: _ClassVar[int]
    EVAL_RESULT_FIELD_NUMBER: _ClassVar[int]
    TASK_FAILED_FIELD_NUMBER: _ClassVar[int]
    TRAJECTORY_FIELD_NUMBER: _ClassVar[int]
    hello: Hello
    heartbeat: Heartbeat
    env_description: EnvDescription
    batch: TransitionBatch
    eval_result: EvalResult
    task_failed: TaskFailed
    trajectory: Trajectory
    def __init__(self, hello: _Optional[_Union[Hello, _Mapping]] = ..., heartbeat: _Optional[_Union[Heartbeat, _Mapping]] = ..., env_description: _Optional[_Union[EnvDescription, _Mapping]] = ..., batch: _Optional[_Union[TransitionBatch, _Mapping]] = ..., eval_result: _Optional[_Union[EvalResult, _Mapping]] = ..., task_failed: _Optional[_Union[TaskFailed, _Mapping]] = ..., trajectory: _Optional[_Union[Trajectory, _Mapping]] = ...) -> None: ...

class ServerMessage(_message.Message):
    __slots__ = ("welcome", "assign", "credits", "policy", "stop", "rejected")
    WELCOME_FIELD_NUMBER: _ClassVar[int]
    ASSIGN_FIELD_NUMBER: _ClassVar[int]
    CREDITS_FIELD_NUMBER: _ClassVar[int]
    POLICY_FIELD_NUMBER: _ClassVar[int]
    STOP_FIELD_NUMBER: _ClassVar[int]
    REJECTED_FIELD_NUMBER: _ClassVar[int]
    welcome: Welcome
    assign: Assign
    credits: Credits
    policy: PolicyUpdate
    stop: Stop
    rejected: Rejected
    def __init__(self, welcome: _Optional[_Union[Welcome, _Mapping]] = ..., assign: _Optional[_Union[Assign, _Mapping]] = ..., credits: _Optional[_Union[Credits, _Mapping]] = ..., policy: _Optional[_Union[PolicyUpdate, _Mapping]] = ..., stop: _Optional[_Union[Stop, _Mapping]] = ..., rejected: _Optional[_Union[Rejected, _Mapping]] = ...) -> None: ...

class Hello(_message.Message):
    __slots__ = ("worker_id", "incarnation", "env_ids", "protocol_version", "max_envs")
    WORKER_ID_FIELD_NUMBER: _ClassVar[int]
    INCARNATION_FIELD_NUMBER: _ClassVar[int]
    ENV_IDS_FIELD_NUMBER: _ClassVar[int]
    PROTOCOL_VERSION_FIELD_NUMBER: _ClassVar[int]
    MAX_ENVS_FIELD_NUMBER: _ClassVar[int]
    worker_id: str
    incarnation: str
    env_ids: _containers.RepeatedScalarFieldContainer[str]
    protocol_version: int
    max_envs: int
    def __init__(self, worker_id: _Optional[str] = ..., incarnation: _Optional[str] = ..., env_ids: _Optional[_Iterable[str]] = ..., protocol_version: _Optional[int] = ..., max_envs: _Optional[int] = ...) -> None: ...

class Welcome(_message.Message):
    __slots__ = ("heartbeat_ms", "lease_ms", "max_message_bytes")
    HEARTBEAT_MS_FIELD_NUMBER: _ClassVar[int]
    LEASE_MS_FIELD_NUMBER: _ClassVar[int]
    MAX_MESSAGE_BYTES_FIELD_NUMBER: _ClassVar[int]
    heartbeat_ms: int
    lease_ms: int
    max_message_bytes: int
    def __init__(self, heartbeat_ms: _Optional[int] = ..., lease_ms: _Optional[int] = ..., max_message_bytes: _Optional[int] = ...) -> None: ...

class Heartbeat(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class Assign(_message.Message):
    __slots__ = ("task_id", "job_id", "kind", "env_id", "seed", "num_envs", "batch_steps", "episodes", "policy_version", "horizon", "deterministic", "noise_correlation")
    TASK_ID_FIELD_NUMBER: _ClassVar[int]
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    ENV_ID_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    NUM_ENVS_FIELD_NUMBER: _ClassVar[int]
    BATCH_STEPS_FIELD_NUMBER: _ClassVar[int]
    EPISODES_FIELD_NUMBER: _ClassVar[int]
    POLICY_VERSION_FIELD_NUMBER: _ClassVar[int]
    HORIZON_FIELD_NUMBER: _ClassVar[int]
    DETERMINISTIC_FIELD_NUMBER: _ClassVar[int]
    NOISE_CORRELATION_FIELD_NUMBER: _ClassVar[int]
    task_id: int
    job_id: str
    kind: TaskKind
    env_id: str
    seed: int
    num_envs: int
    batch_steps: int
    episodes: int
    policy_version: int
    horizon: int
    deterministic: bool
    noise_correlation: float
    def __init__(self, task_id: _Optional[int] = ..., job_id: _Optional[str] = ..., kind: _Optional[_Union[TaskKind, str]] = ..., env_id: _Optional[str] = ..., seed: _Optional[int] = ..., num_envs: _Optional[int] = ..., batch_steps: _Optional[int] = ..., episodes: _Optional[int] = ..., policy_version: _Optional[int] = ..., horizon: _Optional[int] = ..., deterministic: _Optional[bool] = ..., noise_correlation: _Optional[float] = ...) -> None: ...

class Credits(_message.Message):
    __slots__ = ("task_id", "batches")
    TASK_ID_FIELD_NUMBER: _ClassVar[int]
    BATCHES_FIELD_NUMBER: _ClassVar[int]
    task_id: int
    batches: int
    def __init__(self, task_id: _Optional[int] = ..., batches: _Optional[int] = ...) -> None: ...

class PolicyUpdate(_message.Message):
    __slots__ = ("job_id", "version", "weights")
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    job_id: str
    version: int
    weights: bytes
    def __init__(self, job_id: _Optional[str] = ..., version: _Optional[int] = ..., weights: _Optional[bytes] = ...) -> None: ...

class Stop(_message.Message):
    __slots__ = ("reason",)
    REASON_FIELD_NUMBER: _ClassVar[int]
    reason: str
    def __init__(self, reason: _Optional[str] = ...) -> None: ...

class Rejected(_message.Message):
    __slots__ = ("task_id", "reason")
    TASK_ID_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    task_id: int
    reason: str
    def __init__(self, task_id: _Optional[int] = ..., reason: _Optional[str] = ...) -> None: ...

class EnvDescription(_message.Message):
    __slots__ = ("task_id", "env_id", "obs_dim", "act_dim", "act_low", "act_high", "max_episode_steps")
    TASK_ID_FIELD_NUMBER: _ClassVar[int]
    ENV_ID_FIELD_NUMBER: _ClassVar[int]
    OBS_DIM_FIELD_NUMBER: _ClassVar[int]
    ACT_DIM_FIELD_NUMBER: _ClassVar[int]
    ACT_LOW_FIELD_NUMBER: _ClassVar[int]
    ACT_HIGH_FIELD_NUMBER: _ClassVar[int]
    MAX_EPISODE_STEPS_FIELD_NUMBER: _ClassVar[int]
    task_id: int
    env_id: str
    obs_dim: int
    act_dim: int
    act_low: _containers.RepeatedScalarFieldContainer[float]
    act_high: _containers.RepeatedScalarFieldContainer[float]
    max_episode_steps: int
    def __init__(self, task_id: _Optional[int] = ..., env_id: _Optional[str] = ..., obs_dim: _Optional[int] = ..., act_dim: _Optional[int] = ..., act_low: _Optional[_Iterable[float]] = ..., act_high: _Optional[_Iterable[float]] = ..., max_episode_steps: _Optional[int] = ...) -> None: ...

class TransitionBatch(_message.Message):
    __slots__ = ("task_id", "job_id", "policy_version", "seq", "n", "obs_dim", "act_dim", "obs", "actions", "rewards", "next_obs", "terminated", "episode_returns", "episode_lengths")
    TASK_ID_FIELD_NUMBER: _ClassVar[int]
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    POLICY_VERSION_FIELD_NUMBER: _ClassVar[int]
    SEQ_FIELD_NUMBER: _ClassVar[int]
    N_FIELD_NUMBER: _ClassVar[int]
    OBS_DIM_FIELD_NUMBER: _ClassVar[int]
    ACT_DIM_FIELD_NUMBER: _ClassVar[int]
    OBS_FIELD_NUMBER: _ClassVar[int]
    ACTIONS_FIELD_NUMBER: _ClassVar[int]
    REWARDS_FIELD_NUMBER: _ClassVar[int]
    NEXT_OBS_FIELD_NUMBER: _ClassVar[int]
    TERMINATED_FIELD_NUMBER: _ClassVar[int]
    EPISODE_RETURNS_FIELD_NUMBER: _ClassVar[int]
    EPISODE_LENGTHS_FIELD_NUMBER: _ClassVar[int]
    task_id: int
    job_id: str
    policy_version: int
    seq: int
    n: int
    obs_dim: int
    act_dim: int
    obs: bytes
    actions: bytes
    rewards: bytes
    next_obs: bytes
    terminated: bytes
    episode_returns: _containers.RepeatedScalarFieldContainer[float]
    episode_lengths: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, task_id: _Optional[int] = ..., job_id: _Optional[str] = ..., policy_version: _Optional[int] = ..., seq: _Optional[int] = ..., n: _Optional[int] = ..., obs_dim: _Optional[int] = ..., act_dim: _Optional[int] = ..., obs: _Optional[bytes] = ..., actions: _Optional[bytes] = ..., rewards: _Optional[bytes] = ..., next_obs: _Optional[bytes] = ..., terminated: _Optional[bytes] = ..., episode_returns: _Optional[_Iterable[float]] = ..., episode_lengths: _Optional[_Iterable[int]] = ...) -> None: ...

class EvalResult(_message.Message):
    __slots__ = ("task_id", "job_id", "policy_version", "returns", "lengths", "successes", "reached")
    TASK_ID_FIELD_NUMBER: _ClassVar[int]
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    POLICY_VERSION_FIELD_NUMBER: _ClassVar[int]
    RETURNS_FIELD_NUMBER: _ClassVar[int]
    LENGTHS_FIELD_NUMBER: _ClassVar[int]
    SUCCESSES_FIELD_NUMBER: _ClassVar[int]
    REACHED_FIELD_NUMBER: _ClassVar[int]
    task_id: int
    job_id: str
    policy_version: int
    returns: _containers.RepeatedScalarFieldContainer[float]
    lengths: _containers.RepeatedScalarFieldContainer[int]
    successes: _containers.RepeatedScalarFieldContainer[bool]
    reached: _containers.RepeatedScalarFieldContainer[bool]
    def __init__(self, task_id: _Optional[int] = ..., job_id: _Optional[str] = ..., policy_version: _Optional[int] = ..., returns: _Optional[_Iterable[float]] = ..., lengths: _Optional[_Iterable[int]] = ..., successes: _Optional[_Iterable[bool]] = ..., reached: _Optional[_Iterable[bool]] = ...) -> None: ...

class Trajectory(_message.Message):
    __slots__ = ("task_id", "job_id", "policy_version", "episode", "obs_dim", "act_dim", "steps", "obs", "actions", "rewards", "terminated", "length", "episode_return", "success")
    TASK_ID_FIELD_NUMBER: _ClassVar[int]
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    POLICY_VERSION_FIELD_NUMBER: _ClassVar[int]
    EPISODE_FIELD_NUMBER: _ClassVar[int]
    OBS_DIM_FIELD_NUMBER: _ClassVar[int]
    ACT_DIM_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    OBS_FIELD_NUMBER: _ClassVar[int]
    ACTIONS_FIELD_NUMBER: _ClassVar[int]
    REWARDS_FIELD_NUMBER: _ClassVar[int]
    TERMINATED_FIELD_NUMBER: _ClassVar[int]
    LENGTH_FIELD_NUMBER: _ClassVar[int]
    EPISODE_RETURN_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_FIELD_NUMBER: _ClassVar[int]
    task_id: int
    job_id: str
    policy_version: int
    episode: int
    obs_dim: int
    act_dim: int
    steps: int
    obs: bytes
    actions: bytes
    rewards: bytes
    terminated: bytes
    length: int
    episode_return: float
    success: bool
    def __init__(self, task_id: _Optional[int] = ..., job_id: _Optional[str] = ..., policy_version: _Optional[int] = ..., episode: _Optional[int] = ..., obs_dim: _Optional[int] = ..., act_dim: _Optional[int] = ..., steps: _Optional[int] = ..., obs: _Optional[bytes] = ..., actions: _Optional[bytes] = ..., rewards: _Optional[bytes] = ..., terminated: _Optional[bytes] = ..., length: _Optional[int] = ..., episode_return: _Optional[float] = ..., success: _Optional[bool] = ...) -> None: ...

class TaskFailed(_message.Message):
    __slots__ = ("task_id", "error")
    TASK_ID_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    task_id: int
    error: str
    def __init__(self, task_id: _Optional[int] = ..., error: _Optional[str] = ...) -> None: ...
