//! The command line (clap derive). Each subcommand lives in its own file.

use clap::{Parser, Subcommand};

pub mod simulate;

#[derive(Parser, Debug)]
#[command(name = "sinfonia", version, about = "Find hidden dissipative forces in the orbital phase of an inspiralling binary")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Integrate the truth (DOP853) and write the phase history.
    Simulate(simulate::SimulateArgs),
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
    let res = match cli.command {
        Command::Simulate(a) => simulate::run(&a),
    };
    match res {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("sinfonia: error: {e}");
            1
        }
    }
}
