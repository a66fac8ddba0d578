"""`stirl.Client`: the `stirl.v1.JobService` API (proto/stirl/v1/jobs.proto), what the
`stirl` CLI's job commands do, as Python calls."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import grpc

from stirl.connection import Connection
from stirl.errors import InvalidArgument, InvalidDataset, InvalidSpec, from_rpc_error
from stirl.jobs import Event, Job
from stirl.progress import Bar
from stirl.spec import SpecLike, job_spec
from stirl.v1 import jobs_pb2, jobs_pb2_grpc

# The CLI's IMPORT_LIMIT (client/src/main.rs): the largest file that fits one message.
IMPORT_LIMIT = 15 << 20

JobRef = Job | str


def _id(job: JobRef) -> str:
    return job.id if isinstance(job, Job) else job


class Client:
    """A connection to one stirl server.

    Each argument falls back on its environment variable, as the CLI's flags do:
    `server` on STIRL_SERVER (default 127.0.0.1:50051), `token` on STIRL_CLIENT_TOKEN,
    `tls_ca` on STIRL_TLS_CA (a PEM file; TLS when set) and `tls_server_name` on
    STIRL_TLS_SERVER_NAME. `timeout` bounds each single-answer call in seconds
    (None: no bound); `watch` and downloads run as long as they need.

    Every call raises a `stirl.StirlError` subclass carrying the server's message."""

    def __init__(
        self,
        server: str | None = None,
        token: str | None = None,
        tls_ca: str | os.PathLike | None = None,
        tls_server_name: str | None = None,
        timeout: float | None = 60.0,
    ):
        self.connection = Connection.resolve(server, token, tls_ca, tls_server_name)
        self.timeout = timeout
        self._channel = self.connection.channel()
        self._stub = jobs_pb2_grpc.JobServiceStub(self._channel)
        self._metadata = self.connection.metadata()
        self.datasets = Datasets(self)

    def __repr__(self) -> str:
        return f"stirl.Client({self.connection.server!r})"

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._channel.close()

    def _call(self, rpc: str, request: Any, invalid: type[InvalidArgument] = InvalidArgument):
        try:
            method = getattr(self._stub, rpc)
            return method(request, metadata=self._metadata, timeout=self.timeout)
        except grpc.RpcError as e:
            raise from_rpc_error(e, self.connection.server, invalid) from None

    def _stream(self, rpc: str, request: Any) -> Iterator[Any]:
        call = getattr(self._stub, rpc)(request, metadata=self._metadata)
        try:
            yield from call
        except grpc.RpcError as e:
            raise from_rpc_error(e, self.connection.server) from None
        finally:
            call.cancel()  # a no-op once the stream has ended; stops it when the caller breaks off

    def submit(self, spec: SpecLike) -> Job:
        """Submits a job spec: a dict (`{"kind": "rl", "env": ..., "sac": {...}}`) or the
        path of a TOML file like those under examples/. Raises InvalidSpec with the
        server's message (`invalid job spec: sac.lr: ...`) when it is refused."""
        request = jobs_pb2.SubmitJobRequest(spec=job_spec(spec))
        return Job(self._call("SubmitJob", request, InvalidSpec).job)

    def get(self, job: JobRef) -> Job:
        return Job(self._call("GetJob", jobs_pb2.GetJobRequest(id=_id(job))))

    def list(self) -> list[Job]:
        """Every job, oldest first."""
        return [Job(j) for j in self._call("ListJobs", jobs_pb2.ListJobsRequest()).jobs]

    def cancel(self, job: JobRef) -> Job:
        """Cancels a queued or running job; FailedPrecondition when it has already ended."""
        return Job(self._call("CancelJob", jobs_pb2.CancelJobRequest(id=_id(job))))

    def watch(self, job: JobRef, progress: bool = False) -> Iterator[Event]:
        """The job's events until it ends: first its current state, then every change of
        state, progress and metrics. The last event's `job` is the final record. With
        `progress=True`, a tqdm bar follows the env steps (when tqdm is installed)."""
        bar = Bar(_id(job)) if progress else None
        try:
            for message in self._stream("WatchJob", jobs_pb2.WatchJobRequest(id=_id(job))):
                event = Event.from_proto(message)
                if bar is not None:
                    bar.update(event.job)
                yield event
        finally:
            if bar is not None:
                bar.close()

    def artifacts(self, job: JobRef) -> list[jobs_pb2.Artifact]:
        """The run's files: spec, checkpoints, and `metrics.jsonl` and
        `checkpoints/best.txt` once they exist. Each has `name`, `size_bytes` and `kind`."""
        request = jobs_pb2.ListArtifactsRequest(job_id=_id(job))
        return list(self._call("ListArtifacts", request).artifacts)

    def read(self, job: JobRef, name: str) -> bytes:
        """One artifact's bytes, e.g. `read(job, "checkpoints/best.txt")`."""
        request = jobs_pb2.DownloadArtifactRequest(job_id=_id(job), name=name)
        return b"".join(chunk.data for chunk in self._stream("DownloadArtifact", request))

    def download(self, job: JobRef, name: str, dest: str | os.PathLike) -> Path:
        """Writes one artifact to `dest` (a file, or a folder to put it in under its own
        file name) and returns the path. The file appears whole or not at all."""
        dest = Path(dest)
        if dest.is_dir():
            dest = dest / name.rsplit("/", 1)[-1]
        write_atomic(dest, self.read(job, name))
        return dest

    def metrics(self, job: JobRef, frame: bool = False) -> Any:
        """The run's metrics.jsonl as a list of rows `{"step", "tag", "value", "wall_time"}`,
        or, with `frame=True`, a pandas DataFrame of them (pandas is optional)."""
        text = self.read(job, "metrics.jsonl").decode()
        # The learner may be appending: a last line without its newline is left out.
        rows = [json.loads(line) for line in text.split("\n")[:-1] if line]
        if not frame:
            return rows
        try:
            import pandas
        except ImportError as e:
            raise ImportError(
                "metrics(frame=True) needs pandas: pip install 'stirl-client[pandas]'"
            ) from e
        return pandas.DataFrame(rows, columns=["step", "tag", "value", "wall_time"])


class Datasets:
    """`client.datasets`: the demonstration datasets (`stirl datasets ...`)."""

    def __init__(self, client: Client):
        self._client = client

    def import_(
        self, path: str | os.PathLike, env: str, horizon: int | None = None
    ) -> jobs_pb2.Dataset:
        """Registers expert states for `env` from a .npy or .npz file (key `obs`, and
        optionally `acts` and `returns`), or from a Minari or imitation dataset folder,
        which `stirl.formats` converts here first (`horizon` cuts its episodes to that
        many steps; see docs/configuration.md, "Datasets"). The server checks the width
        against the env through a connected worker; InvalidDataset carries its reason
        when it refuses, or the converter's when the folder cannot be read."""
        path = Path(path)
        if path.is_dir():
            from stirl import formats

            converted = formats.convert(path, horizon)
            name, data = converted.upload_name, converted.npz_bytes()
            size = len(data)
        else:
            if horizon is not None:
                raise InvalidDataset(
                    f"{path}: horizon= applies to dataset folders; a .npy or .npz file is "
                    "imported as it is"
                )
            name, data, size = path.name, None, path.stat().st_size
        if size > IMPORT_LIMIT:
            raise InvalidDataset(
                f"{path} is {size / (1 << 20):.1f} MiB; the import limit is 15 MiB"
            )
        request = jobs_pb2.ImportDatasetRequest(
            env=env, file_name=name, data=data if data is not None else path.read_bytes()
        )
        return self._client._call("ImportDataset", request, InvalidDataset)

    def get(self, dataset: str) -> jobs_pb2.Dataset:
        """One dataset's metadata: env, episodes, horizon, obs_dim, returns, source."""
        return self._client._call("GetDataset", jobs_pb2.GetDatasetRequest(id=dataset))

    def read(self, dataset: str) -> bytes:
        """The dataset's `.npz` bytes (`obs (N, T, d)`, ...; docs/configuration.md)."""
        request = jobs_pb2.DownloadDatasetRequest(id=dataset)
        return b"".join(c.data for c in self._client._stream("DownloadDataset", request))

    def download(self, dataset: str, dest: str | os.PathLike) -> Path:
        """Writes the dataset's `.npz` to `dest` (a file, or a folder to put `<id>.npz`
        in) and returns the path; `numpy.load` reads it."""
        dest = Path(dest)
        if dest.is_dir():
            dest = dest / f"{dataset}.npz"
        write_atomic(dest, self.read(dataset))
        return dest

    def list(self) -> list[jobs_pb2.Dataset]:
        return list(self._client._call("ListDatasets", jobs_pb2.ListDatasetsRequest()).datasets)


def write_atomic(path: Path, data: bytes) -> None:
    with tempfile.NamedTemporaryFile(dir=path.parent, prefix=f".{path.name}.", delete=False) as f:
        f.write(data)
    os.replace(f.name, path)
