"""stirl from Python: submit and watch jobs on a stirl server (`stirl.Client`), and use a
checkpoint's policy or learned reward in numpy (`stirl.load_policy`,
`stirl.load_reward`), without torch. `stirl.wrappers.LearnedReward` (needs gymnasium)
puts a learned reward into any Gymnasium env. A newcomer's guide: docs/python.md."""

from stirl.checkpoints import CheckpointError
from stirl.client import Client
from stirl.errors import (
    AuthError,
    FailedPrecondition,
    InvalidArgument,
    InvalidDataset,
    InvalidSpec,
    NotFound,
    PermissionDenied,
    ServerError,
    StirlError,
    Unauthenticated,
    Unavailable,
)
from stirl.jobs import Event, Job, Metric
from stirl.policy import Policy, load_policy
from stirl.reward import RewardFunction, load_reward

__version__ = "0.1.0"

__all__ = [
    "AuthError",
    "CheckpointError",
    "Client",
    "Event",
    "FailedPrecondition",
    "InvalidArgument",
    "InvalidDataset",
    "InvalidSpec",
    "Job",
    "Metric",
    "NotFound",
    "PermissionDenied",
    "Policy",
    "RewardFunction",
    "ServerError",
    "StirlError",
    "Unauthenticated",
    "Unavailable",
    "load_policy",
    "load_reward",
]
