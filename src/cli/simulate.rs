//! `sinfonia simulate`. TODO(helper).

use crate::error::Result;

#[derive(clap::Args, Debug)]
pub struct SimulateArgs {}

pub fn run(_a: &SimulateArgs) -> Result<()> {
    Ok(())
}
