//! `stirl.v1.JobService`: the client API.

use crate::jobs::service::Service;
use crate::store::job_state::JobState;
use std::pin::Pin;
use std::sync::Arc;
use stirl_proto::v1::job_service_server::JobService;
use stirl_proto::v1::*;
use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

/// Chunk size of `DownloadArtifact` and `DownloadDataset`.
pub const CHUNK_BYTES: usize = 1 << 20;

/// Files every run folder may hold that the learner writes without registering
/// them as artifacts: (name, kind). `ListArtifacts` lists them once they exist and
/// `DownloadArtifact` serves them; the names are fixed, so no request can reach
/// outside the run folder.
pub const RUN_FILES: &[(&str, &str)] = &[("metrics.jsonl", "metrics"), ("checkpoints/best.txt", "best")];

/// A file's bytes as a `DownloadArtifact`-style stream of chunks.
fn chunked(bytes: Vec<u8>) -> Vec<Result<ArtifactChunk, Status>> {
    let total = bytes.len() as u64;
    if bytes.is_empty() {
        return vec![Ok(ArtifactChunk { data: vec![], offset: 0, total_size: 0 })];
    }
    bytes.chunks(CHUNK_BYTES).enumerate().map(|(i, c)| Ok(ArtifactChunk { data: c.to_vec(), offset: (i * CHUNK_BYTES) as u64, total_size: total })).collect()
}

pub struct JobApi {
    pub service: Arc<Service>,
}

type Stream<T> = Pin<Box<dyn tokio_stream::Stream<Item = Result<T, Status>> + Send>>;

/// Whether the job has ended (succeeded, failed or cancelled).
pub fn is_final(job: &Job) -> bool {
    matches!(
        stirl_proto::v1::JobState::try_from(job.state),
        Ok(stirl_proto::v1::JobState::Succeeded | stirl_proto::v1::JobState::Failed | stirl_proto::v1::JobState::Cancelled)
    )
}

impl JobApi {
    /// The env's shapes, from a connected worker (at most 30 s). An env the worker
    /// cannot make is INVALID_ARGUMENT, prefixed with `what`.
    async fn describe(&self, env: &str, what: &'static str) -> Result<crate::learn::link::EnvInfo, Status> {
        let probe = self.service.probe_env(env, what)?;
        tokio::time::timeout(std::time::Duration::from_secs(30), probe)
            .await
            .map_err(|_| Status::unavailable(format!("cannot check env `{env}`: no worker answered within 30 s")))?
            .map_err(|_| Status::unavailable(format!("cannot check env `{env}`: the worker went away")))?
            .map_err(|e| Status::invalid_argument(format!("{what}: {e}")))
    }
}

#[tonic::async_trait]
impl JobService for JobApi {
    async fn submit_job(&self, req: Request<SubmitJobRequest>) -> Result<Response<SubmitJobResponse>, Status> {
        let spec = req.into_inner().spec.ok_or_else(|| Status::invalid_argument("invalid job spec: spec: missing"))?;
        // A transfer job's reward must fit the target env's observations, which
        // only a worker can tell: ask one before accepting the job.
        let target = match spec.reward.as_ref().and_then(|r| r.checkpoint.as_ref()) {
            Some(_) if spec.kind == "rl" && !spec.env.trim().is_empty() => Some(self.describe(&spec.env, "invalid job spec").await?),
            _ => None,
        };
        let job = self.service.submit(&spec, target.as_ref())?;
        Ok(Response::new(SubmitJobResponse { job: Some(job) }))
    }

    async fn get_job(&self, req: Request<GetJobRequest>) -> Result<Response<Job>, Status> {
        Ok(Response::new(self.service.job(&req.into_inner().id)?))
    }

    async fn list_jobs(&self, _req: Request<ListJobsRequest>) -> Result<Response<ListJobsResponse>, Status> {
        Ok(Response::new(ListJobsResponse { jobs: self.service.jobs()? }))
    }

    async fn cancel_job(&self, req: Request<CancelJobRequest>) -> Result<Response<Job>, Status> {
        Ok(Response::new(self.service.cancel(&req.into_inner().id)?))
    }

    type WatchJobStream = Stream<JobEvent>;

    async fn watch_job(&self, req: Request<WatchJobRequest>) -> Result<Response<Self::WatchJobStream>, Status> {
        let id = req.into_inner().id;
        let (job, events) = self.service.watch(&id)?;
        let (tx, rx) = mpsc::channel(16);
        let service = self.service.clone();
        tokio::spawn(async move {
            let done = is_final(&job);
            if tx.send(Ok(JobEvent { job: Some(job), metrics: vec![] })).await.is_err() || done {
                return;
            }
            let Some(mut events) = events else { return };
            loop {
                match events.recv().await {
                    Ok(ev) => {
                        let last = ev.job.as_ref().is_some_and(is_final);
                        if tx.send(Ok(ev)).await.is_err() || last {
                            return;
                        }
                    }
                    Err(broadcast::error::RecvError::Lagged(_)) => continue,
                    Err(broadcast::error::RecvError::Closed) => {
                        // The runtime is gone: the job ended. Send its final record.
                        if let Ok(job) = service.job(&id) {
                            let _ = tx.send(Ok(JobEvent { job: Some(job), metrics: vec![] })).await;
                        }
                        return;
                    }
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn list_artifacts(&self, req: Request<ListArtifactsRequest>) -> Result<Response<ListArtifactsResponse>, Status> {
        let job_id = req.into_inner().job_id;
        let mut artifacts = self.service.artifacts(&job_id)?;
        let run_dir = self.service.run_dir(&job_id);
        for (name, kind) in RUN_FILES {
            if let Ok(m) = std::fs::metadata(run_dir.join(name)) {
                if m.is_file() && !artifacts.iter().any(|a| a.name == *name) {
                    artifacts.push(Artifact { job_id: job_id.clone(), name: name.to_string(), size_bytes: m.len(), kind: kind.to_string() });
                }
            }
        }
        Ok(Response::new(ListArtifactsResponse { artifacts }))
    }

    async fn list_datasets(&self, _req: Request<ListDatasetsRequest>) -> Result<Response<ListDatasetsResponse>, Status> {
        Ok(Response::new(ListDatasetsResponse { datasets: self.service.datasets()?.into_iter().map(dataset_to_wire).collect() }))
    }

    async fn get_dataset(&self, req: Request<GetDatasetRequest>) -> Result<Response<Dataset>, Status> {
        Ok(Response::new(dataset_to_wire(self.service.dataset(&req.into_inner().id)?)))
    }

    async fn import_dataset(&self, req: Request<ImportDatasetRequest>) -> Result<Response<Dataset>, Status> {
        let req = req.into_inner();
        if req.env.trim().is_empty() {
            return Err(Status::invalid_argument("invalid dataset: env: missing"));
        }
        if req.data.is_empty() {
            return Err(Status::invalid_argument(format!("invalid dataset: `{}` is empty", req.file_name)));
        }
        let info = self.describe(&req.env, "invalid dataset").await?;
        let service = self.service.clone();
        let meta = tokio::task::spawn_blocking(move || service.import_dataset(&req.env, &req.file_name, &req.data, &info))
            .await
            .map_err(|e| Status::internal(e.to_string()))??;
        Ok(Response::new(dataset_to_wire(meta)))
    }

    type DownloadArtifactStream = Stream<ArtifactChunk>;

    async fn download_artifact(&self, req: Request<DownloadArtifactRequest>) -> Result<Response<Self::DownloadArtifactStream>, Status> {
        let req = req.into_inner();
        let path = if RUN_FILES.iter().any(|(name, _)| *name == req.name) {
            self.service.job(&req.job_id)?;
            self.service.run_dir(&req.job_id).join(&req.name)
        } else {
            self.service.artifact_path(&req.job_id, &req.name)?
        };
        let bytes = tokio::fs::read(&path).await.map_err(|e| Status::not_found(format!("artifact `{}` of job `{}`: {e}", req.name, req.job_id)))?;
        Ok(Response::new(Box::pin(tokio_stream::iter(chunked(bytes)))))
    }

    type DownloadDatasetStream = Stream<ArtifactChunk>;

    async fn download_dataset(&self, req: Request<DownloadDatasetRequest>) -> Result<Response<Self::DownloadDatasetStream>, Status> {
        let id = req.into_inner().id;
        // Only registered ids resolve, so the path stays inside the datasets folder.
        let meta = self.service.dataset(&id)?;
        let path = self.service.config.data_dir.join("datasets").join(format!("{}.npz", meta.id));
        let bytes = tokio::fs::read(&path).await.map_err(|e| Status::not_found(format!("dataset `{id}`: {e}")))?;
        Ok(Response::new(Box::pin(tokio_stream::iter(chunked(bytes)))))
    }
}

fn dataset_to_wire(m: crate::store::dataset::DatasetMeta) -> Dataset {
    Dataset {
        id: m.id,
        env: m.env,
        horizon: m.horizon,
        episodes: m.episodes,
        obs_dim: m.obs_dim,
        act_dim: m.act_dim,
        returns: m.returns,
        mean_return: m.mean_return,
        source: m.source,
        seed: m.seed,
        state_only: m.state_only,
        success_rate: m.success_rate,
    }
}

/// Job states as the CLI names them.
pub fn state_name(state: i32) -> &'static str {
    match stirl_proto::v1::JobState::try_from(state) {
        Ok(stirl_proto::v1::JobState::Queued) => JobState::Queued.as_str(),
        Ok(stirl_proto::v1::JobState::Running) => JobState::Running.as_str(),
        Ok(stirl_proto::v1::JobState::Succeeded) => JobState::Succeeded.as_str(),
        Ok(stirl_proto::v1::JobState::Failed) => JobState::Failed.as_str(),
        Ok(stirl_proto::v1::JobState::Cancelled) => JobState::Cancelled.as_str(),
        _ => "unknown",
    }
}
