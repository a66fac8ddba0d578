//! `stirl`: submit, watch and inspect training jobs, run the server, or run a
//! job end to end on this machine (embedded mode).
#![forbid(unsafe_code)]

use anyhow::Context;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::time::Instant;
use stirl::embedded::{Embedded, LocalArgs};
use stirl::{connect, grpc, progress, read_spec, state_name, Connection};
use stirl_proto::v1::*;

/// `stirl demo`'s budget (docs/algorithms.md, "The transfer study").
const DEMO_IRL_ITERATIONS: u32 = 100;
const DEMO_TRANSFER_STEPS: u64 = 30_000;

/// The flags `stirl demo` and `stirl study` share.
#[derive(Debug, Clone, clap::Args)]
struct StudyArgs {
    #[command(flatten)]
    local: LocalArgs,
    /// Where the PNG, the JSON report and the CSV go (default: DATA_DIR/report).
    #[arg(long)]
    output_dir: Option<PathBuf>,
    /// Target variants, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = stirl::study::VARIANTS.map(String::from))]
    variants: Vec<String>,
}

#[derive(Parser)]
#[command(name = "stirl", version, about = "stirl: inverse RL training service")]
struct Cli {
    #[command(flatten)]
    conn: Connection,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the server until SIGINT/SIGTERM.
    Server(stirl_server::server::ServerArgs),
    /// Run a job on this machine: server, N local workers, live progress, summary.
    Run {
        spec: PathBuf,
        #[command(flatten)]
        local: LocalArgs,
        #[arg(long, env = "STIRL_DATA_DIR", default_value = "./stirl-data")]
        data_dir: PathBuf,
    },
    /// The embedded PointMaze reward-transfer demo: `stirl study` with one seed
    /// and without the true-reward SAC (ST-IRL on the shipped expert trajectory,
    /// then SAC on the learned reward in the five maze variants beside a random policy).
    Demo {
        #[command(flatten)]
        study: StudyArgs,
        /// Seeds (each an ST-IRL job and its transfer jobs).
        #[arg(long, default_value_t = 1)]
        seeds: u32,
        /// ST-IRL iterations.
        #[arg(long, default_value_t = DEMO_IRL_ITERATIONS)]
        irl_iterations: u32,
        /// Env steps of each transfer-phase learner.
        #[arg(long, default_value_t = DEMO_TRANSFER_STEPS)]
        transfer_steps: u64,
        /// Also train SAC on the true reward in each variant, as the study does
        /// (about twice the transfer phase's time).
        #[arg(long)]
        with_true_reward: bool,
        /// Its own folder (not STIRL_DATA_DIR): an earlier demo's jobs may stay in it.
        #[arg(long, default_value = "./stirl-demo")]
        data_dir: PathBuf,
    },
    /// The multi-seed PointMaze transfer study, in embedded mode: per seed, ST-IRL
    /// on the shipped expert trajectory, then per variant SAC on the frozen learned
    /// reward and on the true reward at the same budget and seed, and a random
    /// policy; one table with 95 % intervals over seeds, JSON, CSV and a PNG grid.
    Study {
        #[command(flatten)]
        study: StudyArgs,
        /// Seeds (each an ST-IRL job and its transfer jobs).
        #[arg(long, default_value_t = 5)]
        seeds: u32,
        /// ST-IRL iterations (default: examples/demo/point_maze_st_irl.toml's).
        #[arg(long)]
        irl_iterations: Option<u32>,
        /// Env steps of each transfer-phase learner (default: examples/demo/point_maze_transfer.toml's).
        #[arg(long)]
        transfer_steps: Option<u64>,
        /// Leave out SAC on the true reward (the transfer policy and the random policy only).
        #[arg(long)]
        skip_true_reward: bool,
        /// Its own folder (not STIRL_DATA_DIR): an earlier study's jobs may stay in it.
        #[arg(long, default_value = "./stirl-study")]
        data_dir: PathBuf,
    },
    /// Submit a job spec (TOML).
    Submit {
        spec: PathBuf,
        /// Follow the job until it ends.
        #[arg(long)]
        watch: bool,
    },
    /// Follow a job with a live progress bar until it ends.
    Watch { job: String },
    /// List all jobs.
    List,
    /// Show one job.
    Status { job: String },
    /// Cancel a queued or running job.
    Cancel { job: String },
    /// List a job's artifacts (spec, checkpoints, metrics).
    Artifacts { job: String },
    /// Expert datasets written by collect jobs.
    #[command(subcommand)]
    Datasets(DatasetsCmd),
    /// Submit one job per point of a grid: `--set critic.clip=10,1 --set critic.optimizer=rmsprop,adam`.
    Sweep {
        spec: PathBuf,
        /// KEY=V1,V2,...: a dotted spec key and its values (TOML scalars, or plain strings).
        #[arg(long = "set", value_name = "KEY=V1,V2,...", required = true)]
        set: Vec<String>,
        /// Follow every job until it ends.
        #[arg(long)]
        watch: bool,
    },
    /// Table and PNG of one metric across jobs (final, best, W_est, wall-clock).
    Compare {
        #[arg(required = true)]
        jobs: Vec<String>,
        /// The metric; when no job logged it, eval/return is shown instead.
        #[arg(long, default_value = "eval/expert_ratio")]
        tag: String,
        /// The chart (PNG, 1024x640).
        #[arg(short, long, default_value = "compare.png")]
        output: PathBuf,
    },
    /// Score an IRL job's learned reward against the true reward (Pearson, Spearman, scatter PNG).
    RewardReport {
        job: String,
        /// The reward's checkpoint folder (default: the job's best).
        #[arg(long)]
        checkpoint: Option<String>,
        /// Episodes each collect job rolls out.
        #[arg(long, default_value_t = 10)]
        episodes: u32,
        /// Roll the final policy out deterministically (default: sampling, as the IRL loop does).
        #[arg(long)]
        deterministic: bool,
        /// Which state each true reward r_t is compared at.
        #[arg(long, value_enum, default_value = "next")]
        pairing: stirl::reward_report::Pairing,
        /// The scatter plot (PNG, 1024x640).
        #[arg(short, long, default_value = "report.png")]
        output: PathBuf,
    },
    /// Draw a PointMaze job's maze with rollouts of its policy (PNG), optionally over its learned reward.
    PlotMaze {
        /// The job, or JOB/CHECKPOINT-FOLDER (default: the job's best checkpoint).
        #[arg(required_unless_present = "print_layouts")]
        job: Option<String>,
        /// Episodes the collect job rolls out.
        #[arg(long, default_value_t = 10)]
        episodes: u32,
        /// Sample actions from the policy (default: deterministic, its mean action).
        #[arg(long)]
        stochastic: bool,
        /// Draw the learned reward r_θ(x, y, 0, 0) of an irl job under the rollouts.
        #[arg(long)]
        reward_heatmap: bool,
        /// The picture (PNG, 1000x840).
        #[arg(short, long, default_value = "maze.png")]
        output: PathBuf,
        /// Print the maze layouts this command draws, as JSON, and exit (the tests
        /// check them against the Python env's).
        #[arg(long, conflicts_with_all = ["job", "stochastic", "reward_heatmap"])]
        print_layouts: bool,
    },
    /// Train SAC on a learned reward in several envs, beside SAC on the true
    /// reward and a random policy in each, and print the comparison.
    Transfer {
        /// The reward: an irl job id (its best checkpoint) or JOB/CHECKPOINT-FOLDER.
        reward: String,
        /// Target env ids, comma-separated.
        #[arg(long, value_delimiter = ',', required = true)]
        envs: Vec<String>,
        /// Base rl spec for the learners (default: examples/transfer/point_maze_iv.toml).
        #[arg(long)]
        spec: Option<PathBuf>,
        /// Env steps of each learner (default: the base spec's).
        #[arg(long)]
        steps: Option<u64>,
        /// Also write the report as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Download an artifact.
    Download {
        job: String,
        name: String,
        /// Output file (default: the artifact's file name).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum DatasetsCmd {
    /// List every dataset.
    List,
    /// Show one dataset's metadata and per-episode returns.
    Show { id: String },
    /// Register (N, T, d) expert states from a .npy or .npz file (key `obs`; an .npz may add
    /// the episodes' true returns as `returns` (N,), for IRL's expert ratio and normalized score),
    /// or from a Minari or imitation dataset folder, which the Python client converts
    /// (`$STIRL_PYTHON -m stirl.formats`, default python3).
    Import {
        #[arg(value_name = "PATH")]
        path: PathBuf,
        /// The env the states come from; their width must match its observations.
        #[arg(long)]
        env: String,
        /// Folders only: cut longer episodes to T steps (a truncated episode shorter than
        /// the longest is refused otherwise).
        #[arg(long, value_name = "T")]
        horizon: Option<u32>,
    },
}

/// Largest file `stirl datasets import` sends (under the 16 MiB message limit).
const IMPORT_LIMIT: u64 = 15 << 20;

/// jemalloc, exported as the process's `malloc`, so libtorch uses it too
/// (bench/README.md: glibc's heap trimming made SAC updates up to 1.5x slower).
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

fn main() {
    exit_quietly_on_a_closed_pipe();
    let cli = Cli::parse();
    // The server logs at info; the other commands show their own progress, and
    // embedded mode keeps the server's log to warnings so the progress bar stays readable.
    stirl_server::init_tracing(if matches!(cli.command, Cmd::Server(_)) { "info" } else { "warn" });
    let runtime = tokio::runtime::Runtime::new().expect("can start the tokio runtime");
    match runtime.block_on(run(cli)) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    }
}

/// Output into a closed pipe (`stirl list | head -1`) ends the process quietly with
/// status 141 (128 + SIGPIPE), as any Unix filter ends, instead of a panic message:
/// Rust ignores SIGPIPE, so `println!` sees EPIPE and panics.
fn exit_quietly_on_a_closed_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info.payload().downcast_ref::<String>().map_or("", String::as_str);
        if message.contains("Broken pipe") {
            std::process::exit(141);
        }
        default(info);
    }));
}

/// What `stirl demo` and `stirl study` differ in: their budgets and references.
struct StudyBudget {
    seeds: u32,
    irl_iterations: Option<u32>,
    transfer_steps: Option<u64>,
    true_reward: bool,
}

/// `stirl demo` and `stirl study`: the same run, with their own budgets.
async fn run_study(study: StudyArgs, b: StudyBudget, data_dir: &std::path::Path) -> anyhow::Result<i32> {
    let output_dir = study.output_dir.unwrap_or_else(|| data_dir.join("report"));
    let opt = stirl::study::Options {
        seeds: b.seeds,
        irl_iterations: b.irl_iterations,
        transfer_steps: b.transfer_steps,
        variants: study.variants,
        true_reward: b.true_reward,
        output_dir: &output_dir,
    };
    stirl::study::run(data_dir, &study.local, opt).await
}

fn exit_code(job: &Job) -> i32 {
    if state_name(job) == "succeeded" {
        0
    } else {
        1
    }
}

async fn run(cli: Cli) -> anyhow::Result<i32> {
    match cli.command {
        Cmd::Server(args) => {
            let server = stirl_server::server::start(&args).await?;
            stirl_server::server::termination_signal().await;
            server.shutdown().await;
            Ok(0)
        }
        Cmd::Run { spec, local, data_dir } => run_embedded(&spec, &local, &data_dir).await,
        Cmd::Demo { study, seeds, irl_iterations, transfer_steps, with_true_reward, data_dir } => {
            let budget = StudyBudget { seeds, irl_iterations: Some(irl_iterations), transfer_steps: Some(transfer_steps), true_reward: with_true_reward };
            run_study(study, budget, &data_dir).await
        }
        Cmd::Study { study, seeds, irl_iterations, transfer_steps, skip_true_reward, data_dir } => {
            run_study(study, StudyBudget { seeds, irl_iterations, transfer_steps, true_reward: !skip_true_reward }, &data_dir).await
        }
        Cmd::Submit { spec, watch } => {
            let spec = read_spec(&spec)?;
            let mut client = connect(&cli.conn).await?;
            let job = grpc(client.submit_job(SubmitJobRequest { spec: Some(spec) }).await)?.job.context("server returned no job")?;
            println!("{}", job.id);
            if !watch {
                return Ok(0);
            }
            let started = Instant::now();
            let job = progress::watch(&mut client, &job.id).await?;
            println!("{}", progress::summary(&job, Some(started.elapsed())));
            Ok(exit_code(&job))
        }
        Cmd::Watch { job } => {
            let mut client = connect(&cli.conn).await?;
            let job = progress::watch(&mut client, &job).await?;
            println!("{}", progress::summary(&job, None));
            Ok(exit_code(&job))
        }
        Cmd::List => {
            let mut client = connect(&cli.conn).await?;
            let jobs = grpc(client.list_jobs(ListJobsRequest {}).await)?.jobs;
            println!("{:<16} {:<10} {:>10} {:>10}  {:<24} REASON", "ID", "STATE", "STEPS", "BEST EVAL", "NAME");
            for j in jobs {
                let p = j.progress.unwrap_or_default();
                let best = j.best_eval_return.map(|b| format!("{b:.1}")).unwrap_or_else(|| "-".into());
                println!("{:<16} {:<10} {:>10} {:>10}  {:<24} {}", j.id, state_name(&j), p.env_steps, best, j.name, j.reason);
            }
            Ok(0)
        }
        Cmd::Status { job } => {
            let mut client = connect(&cli.conn).await?;
            let job = grpc(client.get_job(GetJobRequest { id: job }).await)?;
            println!("{}", progress::summary(&job, None));
            Ok(0)
        }
        Cmd::Cancel { job } => {
            let mut client = connect(&cli.conn).await?;
            let job = grpc(client.cancel_job(CancelJobRequest { id: job }).await)?;
            println!("{} {}", job.id, state_name(&job));
            Ok(0)
        }
        Cmd::Artifacts { job } => {
            let mut client = connect(&cli.conn).await?;
            for a in grpc(client.list_artifacts(ListArtifactsRequest { job_id: job }).await)?.artifacts {
                println!("{:<12} {:>10}  {}", a.kind, a.size_bytes, a.name);
            }
            Ok(0)
        }
        Cmd::Datasets(DatasetsCmd::List) => {
            let mut client = connect(&cli.conn).await?;
            println!("{:<14} {:<24} {:>8} {:>8} {:>12}  SOURCE", "ID", "ENV", "EPISODES", "HORIZON", "MEAN RETURN");
            for d in grpc(client.list_datasets(ListDatasetsRequest {}).await)?.datasets {
                let mean = d.mean_return.map(|m| format!("{m:.1}")).unwrap_or_else(|| "-".into());
                println!("{:<14} {:<24} {:>8} {:>8} {:>12}  {}", d.id, d.env, d.episodes, d.horizon, mean, d.source);
            }
            Ok(0)
        }
        Cmd::Datasets(DatasetsCmd::Show { id }) => {
            let mut client = connect(&cli.conn).await?;
            let d = grpc(client.get_dataset(GetDatasetRequest { id }).await)?;
            println!("dataset {}\n  env          {}\n  episodes     {} x {} steps (obs {}, act {})", d.id, d.env, d.episodes, d.horizon, d.obs_dim, d.act_dim);
            println!("  mean return  {}", d.mean_return.map(|m| format!("{m:.2}")).unwrap_or_else(|| "-".into()));
            println!("  returns      {}", d.returns.iter().map(|r| format!("{r:.1}")).collect::<Vec<_>>().join(" "));
            println!("  source       {}", d.source);
            Ok(0)
        }
        Cmd::Datasets(DatasetsCmd::Import { path, env, horizon }) => {
            // A folder is converted first; the temp file goes when `converted` is dropped.
            let converted = if path.is_dir() {
                let converted = stirl::formats::convert_folder(&stirl::formats::python(), &path, horizon)?;
                eprintln!("{}", converted.summary);
                Some(converted)
            } else {
                anyhow::ensure!(horizon.is_none(), "{}: --horizon applies to dataset folders; a .npy or .npz file is imported as it is", path.display());
                None
            };
            let (file, file_name) = match &converted {
                Some(c) => (c.path.clone(), c.file_name()),
                None => (path.clone(), path.file_name().and_then(|f| f.to_str()).unwrap_or_default().to_string()),
            };
            let size = std::fs::metadata(&file).with_context(|| format!("cannot read {}", path.display()))?.len();
            anyhow::ensure!(size <= IMPORT_LIMIT, "{} is {:.1} MiB; the import limit is 15 MiB", path.display(), size as f64 / (1 << 20) as f64);
            let data = std::fs::read(&file).with_context(|| format!("cannot read {}", path.display()))?;
            drop(converted);
            let mut client = connect(&cli.conn).await?;
            let d = grpc(client.import_dataset(ImportDatasetRequest { env, file_name, data }).await)?;
            println!("{} ({} episodes x {} steps of {})", d.id, d.episodes, d.horizon, d.env);
            Ok(0)
        }
        Cmd::Sweep { spec, set, watch } => {
            let axes = set.iter().map(|s| stirl::sweep::parse_set(s)).collect::<anyhow::Result<Vec<_>>>()?;
            let text = std::fs::read_to_string(&spec).with_context(|| format!("cannot read {}", spec.display()))?;
            // Every point is checked before the server is even contacted.
            let points = stirl::sweep::build(&spec.display().to_string(), &text, &axes)?;
            let mut client = connect(&cli.conn).await?;
            stirl::sweep::submit(&mut client, &points, watch).await
        }
        Cmd::Compare { jobs, tag, output } => {
            let mut client = connect(&cli.conn).await?;
            stirl::compare::run(&mut client, &jobs, &tag, &output).await
        }
        Cmd::RewardReport { job, checkpoint, episodes, deterministic, pairing, output } => {
            let mut client = connect(&cli.conn).await?;
            let opt = stirl::reward_report::Options { checkpoint, episodes, deterministic, pairing, output: &output };
            stirl::reward_report::run(&mut client, &job, opt).await
        }
        Cmd::PlotMaze { print_layouts: true, .. } => {
            println!("{}", serde_json::to_string_pretty(&stirl::maze::layouts_json())?);
            Ok(0)
        }
        Cmd::PlotMaze { job, episodes, stochastic, reward_heatmap, output, print_layouts: false } => {
            let job = job.context("name a job")?;
            let mut client = connect(&cli.conn).await?;
            let opt = stirl::plot_maze::Options { episodes, stochastic, reward_heatmap, output: &output };
            stirl::plot_maze::run(&mut client, &job, opt).await
        }
        Cmd::Transfer { reward, envs, spec, steps, json } => {
            let mut base = match &spec {
                Some(path) => read_spec(path)?,
                None => stirl_server::spec::parse_toml(stirl::transfer::DEFAULT_BASE)?,
            };
            if steps.is_some() {
                base.total_env_steps = steps;
            }
            let plans = envs.iter().map(|env| stirl::transfer::plan(&base, &reward, env)).collect::<anyhow::Result<Vec<_>>>()?;
            let mut client = connect(&cli.conn).await?;
            stirl::transfer::check_reward_family(&mut client, &reward, &plans).await?;
            let report = stirl::transfer::run(&mut client, &plans).await?;
            print!("{}", stirl::transfer::table(&report.rows));
            if let Some(path) = json {
                stirl::write_json(&path, &report.rows)?;
            }
            Ok(if report.all_succeeded { 0 } else { 1 })
        }
        Cmd::Download { job, name, output } => {
            let mut client = connect(&cli.conn).await?;
            let out = output.unwrap_or_else(|| PathBuf::from(name.rsplit('/').next().unwrap_or(&name)));
            let bytes = stirl::download_artifact(&mut client, &job, &name).await?;
            stirl_server::store::atomic::write_atomic(&out, &bytes).with_context(|| format!("writing {}", out.display()))?;
            println!("{} ({} bytes)", out.display(), bytes.len());
            Ok(0)
        }
    }
}

async fn run_embedded(spec_path: &std::path::Path, local: &LocalArgs, data_dir: &std::path::Path) -> anyhow::Result<i32> {
    let spec = read_spec(spec_path)?;
    let started = Instant::now();
    let embedded = Embedded::start(data_dir, local).await?;
    let result = async {
        let mut client = embedded.client.clone();
        let job = grpc(client.submit_job(SubmitJobRequest { spec: Some(spec) }).await)?.job.context("server returned no job")?;
        eprintln!("job {} submitted; run folder {}", job.id, data_dir.join("runs").join(&job.id).display());
        match embedded.interruptible(progress::watch(&mut client, &job.id)).await? {
            Some(finished) => Ok(finished),
            None => grpc(client.get_job(GetJobRequest { id: job.id }).await),
        }
    }
    .await;
    embedded.stop().await;
    let job = result?;
    println!("{}", progress::summary(&job, Some(started.elapsed())));
    println!("  run folder   {}", data_dir.join("runs").join(&job.id).display());
    Ok(exit_code(&job))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_connection_flags_belong_to_stirl_and_not_to_stirl_server() {
        let mut cli = Cli::command();
        let server_help = cli.find_subcommand_mut("server").expect("a server subcommand").render_long_help().to_string();
        assert!(server_help.contains("--listen"), "{server_help}");
        for client_flag in ["--server ", "--token", "--tls-ca", "--tls-server-name"] {
            assert!(!server_help.contains(client_flag), "`stirl server --help` lists {client_flag}:\n{server_help}");
        }
        let parsed = Cli::try_parse_from(["stirl", "--server", "gpu-box:50051", "list"]).unwrap();
        assert_eq!(parsed.conn.server, "gpu-box:50051");
        assert!(matches!(parsed.command, Cmd::List));
    }
}
