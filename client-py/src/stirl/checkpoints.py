"""Where a checkpoint's files come from: a folder on disk (`stirl-data/runs/JOB/
checkpoints/step-…`, or one fetched with `stirl download`), or a job on the server,
named as transfer jobs and `stirl plot-maze` name it: `JOB` (its best checkpoint) or
`JOB/FOLDER`. The choice of checkpoint is the CLI's (client/src/rollouts.rs,
resolve_checkpoint): the one named, else the one in `checkpoints/best.txt`, else the
newest that holds the file wanted."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from stirl.errors import NotFound

if TYPE_CHECKING:
    from stirl.client import Client

MANIFEST = "manifest.json"


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded: a missing or malformed file, or tensors that
    do not fit the manifest."""


class Checkpoint:
    """The files of one checkpoint, read into memory. `label` names it in messages."""

    def __init__(self, label: str, files: dict[str, bytes]):
        self.label = label
        self.files = files

    def manifest(self) -> dict[str, Any]:
        try:
            return json.loads(self.files[MANIFEST])
        except (KeyError, ValueError) as e:
            raise CheckpointError(f"{self.label}: unreadable {MANIFEST}: {e}") from None


def is_job_reference(source: str) -> bool:
    """`JOB` or `JOB/FOLDER`, as `stirl plot-maze` accepts them."""
    parts = source.split("/")
    return 1 <= len(parts) <= 2 and all(parts)


def read(source: str | os.PathLike, names: tuple[str, ...], client: Client | None) -> Checkpoint:
    """The files `names` of a checkpoint folder or job reference; the first name is the
    one a job's checkpoint must hold to be chosen. `client` defaults to `stirl.Client()`
    (the STIRL_* environment)."""
    if isinstance(source, os.PathLike) or os.path.isdir(source):
        return _from_folder(Path(source), names)
    if not is_job_reference(source):
        raise FileNotFoundError(
            f"`{source}`: no such checkpoint folder, and not a job (JOB or JOB/FOLDER)"
        )
    if client is not None:
        return _from_server(client, source, names)
    from stirl.client import Client

    with Client() as own:
        return _from_server(own, source, names)


def _from_folder(folder: Path, names: tuple[str, ...]) -> Checkpoint:
    files = {}
    for name in names:
        try:
            files[name] = (folder / name).read_bytes()
        except OSError as e:
            raise CheckpointError(f"{folder}: cannot read {name}: {e.strerror or e}") from None
    return Checkpoint(str(folder), files)


def _from_server(client: Client, reference: str, names: tuple[str, ...]) -> Checkpoint:
    job, _, requested = reference.partition("/")
    wanted = names[0]
    have = sorted(
        {
            a.name.removeprefix("checkpoints/").removesuffix(f"/{wanted}")
            for a in client.artifacts(job)
            if a.name.startswith("checkpoints/")
            and a.name.endswith(f"/{wanted}")
            and a.name.count("/") == 2
        }
    )
    folder = requested or _best(client, job) or (have[-1] if have else "")
    if folder not in have:
        listed = ", ".join(have) or "none"
        what = f"checkpoint `{folder}` with {wanted}" if folder else f"checkpoint with {wanted} yet"
        raise NotFound(f"job {job} has no {what} (it has: {listed})")
    files = {name: client.read(job, f"checkpoints/{folder}/{name}") for name in names}
    return Checkpoint(f"{job}/{folder}", files)


def _best(client: Client, job: str) -> str:
    try:
        return client.read(job, "checkpoints/best.txt").decode().strip()
    except NotFound:
        return ""
