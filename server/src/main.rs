//! `stirl-server`: runs the training server until SIGINT or SIGTERM.
#![forbid(unsafe_code)]

use clap::Parser;

#[derive(Parser)]
#[command(name = "stirl-server", version, about = "The stirl training server")]
struct Cli {
    #[command(flatten)]
    server: stirl_server::server::ServerArgs,
}

/// jemalloc, exported as the process's `malloc`, so libtorch uses it too
/// (bench/README.md: glibc's heap trimming made SAC updates up to 1.5x slower).
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    stirl_server::init_tracing("info");
    let cli = Cli::parse();
    let server = stirl_server::server::start(&cli.server).await?;
    stirl_server::server::termination_signal().await;
    server.shutdown().await;
    Ok(())
}
