//! The command line (clap derive). Each subcommand lives in its own file.

use clap::{Parser, Subcommand};

pub mod bench;
pub mod fit;
pub mod landscape;
pub mod plot;
pub mod run;
pub mod simulate;

#[derive(Parser, Debug)]
#[command(
    name = "sinfonia",
    version,
    about = "Find hidden dissipative forces in the orbital phase of an inspiralling binary"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// The main job: fit the paper's injection and the vacuum null, render the landscape.
    Run(run::RunArgs),
    /// Integrate the truth (DOP853) and write the phase history.
    Simulate(simulate::SimulateArgs),
    /// Benchmark the arms against the truth (SPEC Table 1).
    Bench(bench::BenchArgs),
    /// Fit a hidden drag to a phase history.
    Fit(fit::FitArgs),
    /// Render the residual landscape over (kappa, p).
    Landscape(landscape::LandscapeArgs),
}

/// Parse arguments, run, and return the process exit code.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    // an output directory this run creates is removed again if the run fails before
    // writing anything into it (remove_dir only removes an empty directory)
    let new_dir = match &cli.command {
        Command::Run(a) => Some(a.out.clone()),
        Command::Fit(a) => a.out.clone(),
        _ => None,
    }
    .filter(|d| !d.exists());
    let res = match cli.command {
        Command::Run(a) => run::run(&a),
        Command::Simulate(a) => simulate::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Fit(a) => fit::run(&a),
        Command::Landscape(a) => landscape::run(&a),
    };
    match res {
        Ok(()) => 0,
        Err(e) => {
            if let Some(d) = new_dir {
                let _ = std::fs::remove_dir(d);
            }
            eprintln!("sinfonia: error: {e}");
            1
        }
    }
}
