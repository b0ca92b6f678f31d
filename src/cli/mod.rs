//! The command line (clap derive). Each subcommand lives in its own file.
//!
//! The argument structs' doc comments are clap's `--help` text, printed as written: there
//! `[noise]` names a spec table and `<name>` a placeholder, which rustdoc would read as a link
//! and an HTML tag; those two lints are off for this layer only.
#![allow(rustdoc::broken_intra_doc_links, rustdoc::invalid_html_tags)]

use crate::error::{Error, Result};
use clap::{Parser, Subcommand};
use std::io::Write as _;

pub mod bench;
pub mod campaign;
pub mod compare;
pub mod fit;
pub mod forecast;
pub mod landscape;
pub mod plot;
pub mod run;
pub mod sample;
pub mod simulate;
pub mod train;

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
    /// Forecast the minimum detectable drag amplitude against the phase noise.
    Forecast(forecast::ForecastArgs),
    /// Sample the posterior (auto, smc, importance, ensemble or nested), with the evidence and the Bayes factor.
    Sample(sample::SampleArgs),
    /// Train a learned arm's network (SINFONIA) and write its weight file.
    Train(train::TrainArgs),
    /// Injection–recovery campaigns: run (a shard of) one, merge it (PP plot, KS), or write Slurm scripts.
    Campaign(campaign::CampaignArgs),
    /// Compare models (vacuum, accel, power-law, power-law+accel) on one history: evidences, Bayes factors, chi^2/dof, verdicts, correlations.
    Compare(compare::CompareArgs),
}

/// Write formatted text to standard output and flush it; a closed or full stdout is an
/// [`Error::Stdout`] (exit 1 with a message), never a panic. Used by [`outln!`](crate::outln)
/// and [`out!`](crate::out).
pub fn write_stdout(args: std::fmt::Arguments<'_>) -> Result<()> {
    let mut o = std::io::stdout().lock();
    o.write_fmt(args).map_err(Error::stdout)?;
    o.flush().map_err(Error::stdout)
}

/// Raw bytes to standard output, as [`write_stdout`].
pub fn write_stdout_bytes(b: &[u8]) -> Result<()> {
    let mut o = std::io::stdout().lock();
    o.write_all(b).map_err(Error::stdout)?;
    o.flush().map_err(Error::stdout)
}

/// `println!` that returns `Result<(), Error>` instead of panicking on a closed or full
/// stdout: `outln!("{x}")?;`.
#[macro_export]
macro_rules! outln {
    () => {
        $crate::cli::write_stdout(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` that returns `Result<(), Error>` (see [`outln!`](crate::outln)).
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(format_args!($($arg)*))
    };
}

/// Parse arguments, run, and return the process exit code: 0 on success, 1 on an error
/// (`sinfonia: error: ...` on stderr), 2 on a usage error, 130/143 on SIGINT/SIGTERM.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            if e.use_stderr() {
                // clap's own `error: ...`, with our prefix like every other error
                let text = e.render().to_string();
                errp!("sinfonia: {}", text);
                return 2;
            }
            // --help, --version: a closed stdout is no failure worth a message here
            let _ = e.print();
            return 0;
        }
    };
    crate::output::install_signal_cleanup();
    // an output directory this run creates is removed again if the run fails before
    // writing anything into it (remove_dir only removes an empty directory)
    let new_dir = match &cli.command {
        Command::Run(a) => Some(a.out.clone()),
        Command::Fit(a) => a.out.clone(),
        Command::Forecast(a) => a.out.clone(),
        Command::Sample(a) => Some(a.out.clone()),
        Command::Compare(a) => a.out.clone(),
        _ => None,
    }
    .filter(|d| !d.exists());
    let res = match cli.command {
        Command::Run(a) => run::run(&a),
        Command::Simulate(a) => simulate::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Fit(a) => fit::run(&a),
        Command::Landscape(a) => landscape::run(&a),
        Command::Forecast(a) => forecast::run(&a),
        Command::Sample(a) => sample::run(&a),
        Command::Train(a) => train::run(&a),
        Command::Campaign(a) => campaign::run(&a),
        Command::Compare(a) => compare::run(&a),
    };
    match res {
        Ok(()) => 0,
        Err(e) => {
            if let Some(d) = new_dir {
                let _ = std::fs::remove_dir(d);
            }
            errln!("sinfonia: error: {e}");
            1
        }
    }
}
