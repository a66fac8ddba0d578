from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class JobState(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    JOB_STATE_UNSPECIFIED: _ClassVar[JobState]
    JOB_STATE_QUEUED: _ClassVar[JobState]
    JOB_STATE_RUNNING: _ClassVar[JobState]
    JOB_STATE_SUCCEEDED: _ClassVar[JobState]
    JOB_STATE_FAILED: _ClassVar[JobState]
    JOB_STATE_CANCELLED: _ClassVar[JobState]
JOB_STATE_UNSPECIFIED: JobState
JOB_STATE_QUEUED: JobState
JOB_STATE_RUNNING: JobState
JOB_STATE_SUCCEEDED: JobState
JOB_STATE_FAILED: JobState
JOB_STATE_CANCELLED: JobState

class JobSpec(_message.Message):
    __slots__ = ("kind", "name", "env", "seed", "total_env_steps", "sac", "rollout", "eval", "learner", "algorithm", "dataset", "expert_trajs", "horizon", "irl", "critic", "reward", "collect")
    KIND_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    ENV_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    TOTAL_ENV_STEPS_FIELD_NUMBER: _ClassVar[int]
    SAC_FIELD_NUMBER: _ClassVar[int]
    ROLLOUT_FIELD_NUMBER: _ClassVar[int]
    EVAL_FIELD_NUMBER: _ClassVar[int]
    LEARNER_FIELD_NUMBER: _ClassVar[int]
    ALGORITHM_FIELD_NUMBER: _ClassVar[int]
    DATASET_FIELD_NUMBER: _ClassVar[int]
    EXPERT_TRAJS_FIELD_NUMBER: _ClassVar[int]
    HORIZON_FIELD_NUMBER: _ClassVar[int]
    IRL_FIELD_NUMBER: _ClassVar[int]
    CRITIC_FIELD_NUMBER: _ClassVar[int]
    REWARD_FIELD_NUMBER: _ClassVar[int]
    COLLECT_FIELD_NUMBER: _ClassVar[int]
    kind: str
    name: str
    env: str
    seed: int
    total_env_steps: int
    sac: SacSpec
    rollout: RolloutSpec
    eval: EvalSpec
    learner: LearnerSpec
    algorithm: str
    dataset: str
    expert_trajs: int
    horizon: int
    irl: IrlSpec
    critic: CriticSpec
    reward: RewardSpec
    collect: CollectSpec
    def __init__(self, kind: _Optional[str] = ..., name: _Optional[str] = ..., env: _Optional[str] = ..., seed: _Optional[int] = ..., total_env_steps: _Optional[int] = ..., sac: _Optional[_Union[SacSpec, _Mapping]] = ..., rollout: _Optional[_Union[RolloutSpec, _Mapping]] = ..., eval: _Optional[_Union[EvalSpec, _Mapping]] = ..., learner: _Optional[_Union[LearnerSpec, _Mapping]] = ..., algorithm: _Optional[str] = ..., dataset: _Optional[str] = ..., expert_trajs: _Optional[int] = ..., horizon: _Optional[int] = ..., irl: _Optional[_Union[IrlSpec, _Mapping]] = ..., critic: _Optional[_Union[CriticSpec, _Mapping]] = ..., reward: _Optional[_Union[RewardSpec, _Mapping]] = ..., collect: _Optional[_Union[CollectSpec, _Mapping]] = ...) -> None: ...

class IrlSpec(_message.Message):
    __slots__ = ("iterations", "sac_steps_per_iter", "agent_trajs_per_iter", "disc_iters", "disc_batch", "reward_steps_per_iter", "reward_lr", "reward_weight_decay", "cov_with_expert", "resample_episodes", "eval_every", "constraint", "divergence", "reward_source", "reward_scale", "normalize_obs")
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    SAC_STEPS_PER_ITER_FIELD_NUMBER: _ClassVar[int]
    AGENT_TRAJS_PER_ITER_FIELD_NUMBER: _ClassVar[int]
    DISC_ITERS_FIELD_NUMBER: _ClassVar[int]
    DISC_BATCH_FIELD_NUMBER: _ClassVar[int]
    REWARD_STEPS_PER_ITER_FIELD_NUMBER: _ClassVar[int]
    REWARD_LR_FIELD_NUMBER: _ClassVar[int]
    REWARD_WEIGHT_DECAY_FIELD_NUMBER: _ClassVar[int]
    COV_WITH_EXPERT_FIELD_NUMBER: _ClassVar[int]
    RESAMPLE_EPISODES_FIELD_NUMBER: _ClassVar[int]
    EVAL_EVERY_FIELD_NUMBER: _ClassVar[int]
    CONSTRAINT_FIELD_NUMBER: _ClassVar[int]
    DIVERGENCE_FIELD_NUMBER: _ClassVar[int]
    REWARD_SOURCE_FIELD_NUMBER: _ClassVar[int]
    REWARD_SCALE_FIELD_NUMBER: _ClassVar[int]
    NORMALIZE_OBS_FIELD_NUMBER: _ClassVar[int]
    iterations: int
    sac_steps_per_iter: int
    agent_trajs_per_iter: int
    disc_iters: int
    disc_batch: int
    reward_steps_per_iter: int
    reward_lr: float
    reward_weight_decay: float
    cov_with_expert: bool
    resample_episodes: int
    eval_every: int
    constraint: str
    divergence: str
    reward_source: str
    reward_scale: float
    normalize_obs: bool
    def __init__(self, iterations: _Optional[int] = ..., sac_steps_per_iter: _Optional[int] = ..., agent_trajs_per_iter: _Optional[int] = ..., disc_iters: _Optional[int] = ..., disc_batch: _Optional[int] = ..., reward_steps_per_iter: _Optional[int] = ..., reward_lr: _Optional[float] = ..., reward_weight_decay: _Optional[float] = ..., cov_with_expert: _Optional[bool] = ..., resample_episodes: _Optional[int] = ..., eval_every: _Optional[int] = ..., constraint: _Optional[str] = ..., divergence: _Optional[str] = ..., reward_source: _Optional[str] = ..., reward_scale: _Optional[float] = ..., normalize_obs: _Optional[bool] = ...) -> None: ...

class CriticSpec(_message.Message):
    __slots__ = ("optimizer", "lr", "weight_decay", "clip", "blocks", "hidden")
    OPTIMIZER_FIELD_NUMBER: _ClassVar[int]
    LR_FIELD_NUMBER: _ClassVar[int]
    WEIGHT_DECAY_FIELD_NUMBER: _ClassVar[int]
    CLIP_FIELD_NUMBER: _ClassVar[int]
    LAMBDA_FIELD_NUMBER: _ClassVar[int]
    BLOCKS_FIELD_NUMBER: _ClassVar[int]
    HIDDEN_FIELD_NUMBER: _ClassVar[int]
    optimizer: str
    lr: float
    weight_decay: float
    clip: float
    blocks: int
    hidden: int
    def __init__(self, optimizer: _Optional[str] = ..., lr: _Optional[float] = ..., weight_decay: _Optional[float] = ..., clip: _Optional[float] = ..., blocks: _Optional[int] = ..., hidden: _Optional[int] = ..., **kwargs) -> None: ...

class RewardSpec(_message.Message):
    __slots__ = ("hidden", "checkpoint", "bound", "inputs", "background_low", "background_high", "background_weight", "background_states", "background_slope", "gradient_penalty", "scale", "input_noise")
    HIDDEN_FIELD_NUMBER: _ClassVar[int]
    CHECKPOINT_FIELD_NUMBER: _ClassVar[int]
    BOUND_FIELD_NUMBER: _ClassVar[int]
    INPUTS_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_LOW_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_HIGH_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_WEIGHT_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_STATES_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_SLOPE_FIELD_NUMBER: _ClassVar[int]
    GRADIENT_PENALTY_FIELD_NUMBER: _ClassVar[int]
    SCALE_FIELD_NUMBER: _ClassVar[int]
    INPUT_NOISE_FIELD_NUMBER: _ClassVar[int]
    hidden: int
    checkpoint: str
    bound: str
    inputs: _containers.RepeatedScalarFieldContainer[int]
    background_low: _containers.RepeatedScalarFieldContainer[float]
    background_high: _containers.RepeatedScalarFieldContainer[float]
    background_weight: float
    background_states: int
    background_slope: float
    gradient_penalty: float
    scale: float
    input_noise: float
    def __init__(self, hidden: _Optional[int] = ..., checkpoint: _Optional[str] = ..., bound: _Optional[str] = ..., inputs: _Optional[_Iterable[int]] = ..., background_low: _Optional[_Iterable[float]] = ..., background_high: _Optional[_Iterable[float]] = ..., background_weight: _Optional[float] = ..., background_states: _Optional[int] = ..., background_slope: _Optional[float] = ..., gradient_penalty: _Optional[float] = ..., scale: _Optional[float] = ..., input_noise: _Optional[float] = ...) -> None: ...

class CollectSpec(_message.Message):
    __slots__ = ("job", "checkpoint", "episodes", "deterministic", "random")
    JOB_FIELD_NUMBER: _ClassVar[int]
    CHECKPOINT_FIELD_NUMBER: _ClassVar[int]
    EPISODES_FIELD_NUMBER: _ClassVar[int]
    DETERMINISTIC_FIELD_NUMBER: _ClassVar[int]
    RANDOM_FIELD_NUMBER: _ClassVar[int]
    job: str
    checkpoint: str
    episodes: int
    deterministic: bool
    random: bool
    def __init__(self, job: _Optional[str] = ..., checkpoint: _Optional[str] = ..., episodes: _Optional[int] = ..., deterministic: _Optional[bool] = ..., random: _Optional[bool] = ...) -> None: ...

class SacSpec(_message.Message):
    __slots__ = ("hidden", "lr", "batch_size", "buffer_size", "gamma", "tau", "alpha", "initial_alpha", "target_entropy", "learning_starts", "update_to_data", "rate_tolerance", "push_every", "auto_alpha", "noise_correlation")
    HIDDEN_FIELD_NUMBER: _ClassVar[int]
    LR_FIELD_NUMBER: _ClassVar[int]
    BATCH_SIZE_FIELD_NUMBER: _ClassVar[int]
    BUFFER_SIZE_FIELD_NUMBER: _ClassVar[int]
    GAMMA_FIELD_NUMBER: _ClassVar[int]
    TAU_FIELD_NUMBER: _ClassVar[int]
    ALPHA_FIELD_NUMBER: _ClassVar[int]
    INITIAL_ALPHA_FIELD_NUMBER: _ClassVar[int]
    TARGET_ENTROPY_FIELD_NUMBER: _ClassVar[int]
    LEARNING_STARTS_FIELD_NUMBER: _ClassVar[int]
    UPDATE_TO_DATA_FIELD_NUMBER: _ClassVar[int]
    RATE_TOLERANCE_FIELD_NUMBER: _ClassVar[int]
    PUSH_EVERY_FIELD_NUMBER: _ClassVar[int]
    AUTO_ALPHA_FIELD_NUMBER: _ClassVar[int]
    NOISE_CORRELATION_FIELD_NUMBER: _ClassVar[int]
    hidden: _containers.RepeatedScalarFieldContainer[int]
    lr: float
    batch_size: int
    buffer_size: int
    gamma: float
    tau: float
    alpha: float
    initial_alpha: float
    target_entropy: float
    learning_starts: int
    update_to_data: float
    rate_tolerance: int
    push_every: int
    auto_alpha: bool
    noise_correlation: float
    def __init__(self, hidden: _Optional[_Iterable[int]] = ..., lr: _Optional[float] = ..., batch_size: _Optional[int] = ..., buffer_size: _Optional[int] = ..., gamma: _Optional[float] = ..., tau: _Optional[float] = ..., alpha: _Optional[float] = ..., initial_alpha: _Optional[float] = ..., target_entropy: _Optional[float] = ..., learning_starts: _Optional[int] = ..., update_to_data: _Optional[float] = ..., rate_tolerance: _Optional[int] = ..., push_every: _Optional[int] = ..., auto_alpha: _Optional[bool] = ..., noise_correlation: _Optional[float] = ...) -> None: ...

class RolloutSpec(_message.Message):
    __slots__ = ("envs_per_worker", "batch_steps", "max_workers")
    ENVS_PER_WORKER_FIELD_NUMBER: _ClassVar[int]
    BATCH_STEPS_FIELD_NUMBER: _ClassVar[int]
    MAX_WORKERS_FIELD_NUMBER: _ClassVar[int]
    envs_per_worker: int
    batch_steps: int
    max_workers: int
    def __init__(self, envs_per_worker: _Optional[int] = ..., batch_steps: _Optional[int] = ..., max_workers: _Optional[int] = ...) -> None: ...

class EvalSpec(_message.Message):
    __slots__ = ("every_steps", "episodes")
    EVERY_STEPS_FIELD_NUMBER: _ClassVar[int]
    EPISODES_FIELD_NUMBER: _ClassVar[int]
    every_steps: int
    episodes: int
    def __init__(self, every_steps: _Optional[int] = ..., episodes: _Optional[int] = ...) -> None: ...

class LearnerSpec(_message.Message):
    __slots__ = ("device", "threads")
    DEVICE_FIELD_NUMBER: _ClassVar[int]
    THREADS_FIELD_NUMBER: _ClassVar[int]
    device: str
    threads: int
    def __init__(self, device: _Optional[str] = ..., threads: _Optional[int] = ...) -> None: ...

class Progress(_message.Message):
    __slots__ = ("env_steps", "total_env_steps", "updates", "updates_per_s", "env_steps_per_s", "episodic_return", "eval_return", "workers", "policy_version", "eval_success_rate")
    ENV_STEPS_FIELD_NUMBER: _ClassVar[int]
    TOTAL_ENV_STEPS_FIELD_NUMBER: _ClassVar[int]
    UPDATES_FIELD_NUMBER: _ClassVar[int]
    UPDATES_PER_S_FIELD_NUMBER: _ClassVar[int]
    ENV_STEPS_PER_S_FIELD_NUMBER: _ClassVar[int]
    EPISODIC_RETURN_FIELD_NUMBER: _ClassVar[int]
    EVAL_RETURN_FIELD_NUMBER: _ClassVar[int]
    WORKERS_FIELD_NUMBER: _ClassVar[int]
    POLICY_VERSION_FIELD_NUMBER: _ClassVar[int]
    EVAL_SUCCESS_RATE_FIELD_NUMBER: _ClassVar[int]
    env_steps: int
    total_env_steps: int
    updates: int
    updates_per_s: float
    env_steps_per_s: float
    episodic_return: float
    eval_return: float
    workers: int
    policy_version: int
    eval_success_rate: float
    def __init__(self, env_steps: _Optional[int] = ..., total_env_steps: _Optional[int] = ..., updates: _Optional[int] = ..., updates_per_s: _Optional[float] = ..., env_steps_per_s: _Optional[float] = ..., episodic_return: _Optional[float] = ..., eval_return: _Optional[float] = ..., workers: _Optional[int] = ..., policy_version: _Optional[int] = ..., eval_success_rate: _Optional[float] = ...) -> None: ...

class Job(_message.Message):
    __slots__ = ("id", "name", "state", "reason", "spec", "progress", "created_unix_ms", "updated_unix_ms", "best_eval_return")
    ID_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    SPEC_FIELD_NUMBER: _ClassVar[int]
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    CREATED_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    UPDATED_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    BEST_EVAL_RETURN_FIELD_NUMBER: _ClassVar[int]
    id: str
    name: str
    state: JobState
    reason: str
    spec: JobSpec
    progress: Progress
    created_unix_ms: int
    updated_unix_ms: int
    best_eval_return: float
    def __init__(self, id: _Optional[str] = ..., name: _Optional[str] = ..., state: _Optional[_Union[JobState, str]] = ..., reason: _Optional[str] = ..., spec: _Optional[_Union[JobSpec, _Mapping]] = ..., progress: _Optional[_Union[Progress, _Mapping]] = ..., created_unix_ms: _Optional[int] = ..., updated_unix_ms: _Optional[int] = ..., best_eval_return: _Optional[float] = ...) -> None: ...

class MetricPoint(_message.Message):
    __slots__ = ("tag", "step", "value")
    TAG_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    VALUE_FIELD_NUMBER: _ClassVar[int]
    tag: str
    step: int
    value: float
    def __init__(self, tag: _Optional[str] = ..., step: _Optional[int] = ..., value: _Optional[float] = ...) -> None: ...

class JobEvent(_message.Message):
    __slots__ = ("job", "metrics")
    JOB_FIELD_NUMBER: _ClassVar[int]
    METRICS_FIELD_NUMBER: _ClassVar[int]
    job: Job
    metrics: _containers.RepeatedCompositeFieldContainer[MetricPoint]
    def __init__(self, job: _Optional[_Union[Job, _Mapping]] = ..., metrics: _Optional[_Iterable[_Union[MetricPoint, _Mapping]]] = ...) -> None: ...

class SubmitJobRequest(_message.Message):
    __slots__ = ("spec",)
    SPEC_FIELD_NUMBER: _ClassVar[int]
    spec: JobSpec
    def __init__(self, spec: _Optional[_Union[JobSpec, _Mapping]] = ...) -> None: ...

class SubmitJobResponse(_message.Message):
    __slots__ = ("job",)
    JOB_FIELD_NUMBER: _ClassVar[int]
    job: Job
    def __init__(self, job: _Optional[_Union[Job, _Mapping]] = ...) -> None: ...

class GetJobRequest(_message.Message):
    __slots__ = ("id",)
    ID_FIELD_NUMBER: _ClassVar[int]
    id: str
    def __init__(self, id: _Optional[str] = ...) -> None: ...

class ListJobsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ListJobsResponse(_message.Message):
    __slots__ = ("jobs",)
    JOBS_FIELD_NUMBER: _ClassVar[int]
    jobs: _containers.RepeatedCompositeFieldContainer[Job]
    def __init__(self, jobs: _Optional[_Iterable[_Union[Job, _Mapping]]] = ...) -> None: ...

class CancelJobRequest(_message.Message):
    __slots__ = ("id",)
    ID_FIELD_NUMBER: _ClassVar[int]
    id: str
    def __init__(self, id: _Optional[str] = ...) -> None: ...

class WatchJobRequest(_message.Message):
    __slots__ = ("id",)
    ID_FIELD_NUMBER: _ClassVar[int]
    id: str
    def __init__(self, id: _Optional[str] = ...) -> None: ...

class Artifact(_message.Message):
    __slots__ = ("job_id", "name", "size_bytes", "kind")
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    SIZE_BYTES_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    job_id: str
    name: str
    size_bytes: int
    kind: str
    def __init__(self, job_id: _Optional[str] = ..., name: _Optional[str] = ..., size_bytes: _Optional[int] = ..., kind: _Optional[str] = ...) -> None: ...

class ListArtifactsRequest(_message.Message):
    __slots__ = ("job_id",)
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    job_id: str
    def __init__(self, job_id: _Optional[str] = ...) -> None: ...

class ListArtifactsResponse(_message.Message):
    __slots__ = ("artifacts",)
    ARTIFACTS_FIELD_NUMBER: _ClassVar[int]
    artifacts: _containers.RepeatedCompositeFieldContainer[Artifact]
    def __init__(self, artifacts: _Optional[_Iterable[_Union[Artifact, _Mapping]]] = ...) -> None: ...

class DownloadArtifactRequest(_message.Message):
    __slots__ = ("job_id", "name")
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    job_id: str
    name: str
    def __init__(self, job_id: _Optional[str] = ..., name: _Optional[str] = ...) -> None: ...

class ArtifactChunk(_message.Message):
    __slots__ = ("data", "offset", "total_size")
    DATA_FIELD_NUMBER: _ClassVar[int]
    OFFSET_FIELD_NUMBER: _ClassVar[int]
    TOTAL_SIZE_FIELD_NUMBER: _ClassVar[int]
    data: bytes
    offset: int
    total_size: int
    def __init__(self, data: _Optional[bytes] = ..., offset: _Optional[int] = ..., total_size: _Optional[int] = ...) -> None: ...

class Dataset(_message.Message):
    __slots__ = ("id", "env", "horizon", "episodes", "obs_dim", "act_dim", "returns", "mean_return", "source", "seed", "state_only", "success_rate")
    ID_FIELD_NUMBER: _ClassVar[int]
    ENV_FIELD_NUMBER: _ClassVar[int]
    HORIZON_FIELD_NUMBER: _ClassVar[int]
    EPISODES_FIELD_NUMBER: _ClassVar[int]
    OBS_DIM_FIELD_NUMBER: _ClassVar[int]
    ACT_DIM_FIELD_NUMBER: _ClassVar[int]
    RETURNS_FIELD_NUMBER: _ClassVar[int]
    MEAN_RETURN_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    STATE_ONLY_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_RATE_FIELD_NUMBER: _ClassVar[int]
    id: str
    env: str
    horizon: int
    episodes: int
    obs_dim: int
    act_dim: int
    returns: _containers.RepeatedScalarFieldContainer[float]
    mean_return: float
    source: str
    seed: int
    state_only: bool
    success_rate: float
    def __init__(self, id: _Optional[str] = ..., env: _Optional[str] = ..., horizon: _Optional[int] = ..., episodes: _Optional[int] = ..., obs_dim: _Optional[int] = ..., act_dim: _Optional[int] = ..., returns: _Optional[_Iterable[float]] = ..., mean_return: _Optional[float] = ..., source: _Optional[str] = ..., seed: _Optional[int] = ..., state_only: _Optional[bool] = ..., success_rate: _Optional[float] = ...) -> None: ...

class ListDatasetsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ListDatasetsResponse(_message.Message):
    __slots__ = ("datasets",)
    DATASETS_FIELD_NUMBER: _ClassVar[int]
    datasets: _containers.RepeatedCompositeFieldContainer[Dataset]
    def __init__(self, datasets: _Optional[_Iterable[_Union[Dataset, _Mapping]]] = ...) -> None: ...

class GetDatasetRequest(_message.Message):
    __slots__ = ("id",)
    ID_FIELD_NUMBER: _ClassVar[int]
    id: str
    def __init__(self, id: _Optional[str] = ...) -> None: ...

class DownloadDatasetRequest(_message.Message):
    __slots__ = ("id",)
    ID_FIELD_NUMBER: _ClassVar[int]
    id: str
    def __init__(self, id: _Optional[str] = ...) -> None: ...

class ImportDatasetRequest(_message.Message):
    __slots__ = ("env", "file_name", "data")
    ENV_FIELD_NUMBER: _ClassVar[int]
    FILE_NAME_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    env: str
    file_name: str
    data: bytes
    def __init__(self, env: _Optional[str] = ..., file_name: _Optional[str] = ..., data: _Optional[bytes] = ...) -> None: ...
