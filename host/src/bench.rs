//! `agentic-robot bench`: measurements of the host itself, printed as numbers.
use anyhow::Result;

#[derive(clap::Subcommand, Debug)]
pub enum BenchCommand {
    /// Resume latency (process start to first new durable phase) against ledger size.
    Resume {
        /// Ledger sizes to measure, in committed rounds.
        #[arg(long, value_delimiter = ',', default_value = "10,1000,10000")]
        rounds: Vec<u64>,
        /// Resumes timed per size.
        #[arg(long, default_value_t = 15)]
        samples: usize,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(cmd: BenchCommand) -> Result<i32> {
    match cmd {
        BenchCommand::Resume { .. } => anyhow::bail!("not yet"),
    }
}
