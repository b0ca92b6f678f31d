//! `sinfonia train ID --seed S`: train a learned arm's network from one-window force-law
//! solves and write its weight file (the shipped files in `weights/` are reproduced bit for
//! bit: same inputs, same bits, whatever the thread count).

use crate::error::{Error, Result};
use crate::maps::chain::WindowRule;
use crate::maps::nn::j0::{self, J0Config, NnJ0, NnJ0Id};
use crate::maps::nn::j1::{self, J1NnConfig, NnJ1, NnJ1Id};
use crate::maps::nn::j2k::{self, J2kNnConfig, NnJ2k, NnJ2kId};
use crate::maps::nn::{train, NnId, TrainConfig};
use crate::maps::registry::ArmFamily;
use crate::nn::weights::Save;
use crate::outln;
use crate::output::{atomic_write, check_output_dir, check_writable, refuse_overwrite_inputs};
use crate::physics::system::System;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Learned arm as a bench id, e.g. `nn-j2-res:base=omega2,secular@orbit`,
    /// `nn-j2@isco`, `nn-j2-ladder@orbit` (the ladder trains across windows; its window
    /// only has to be one it covers), `nn-j2k-mlp@isco`, `nn-j1-rem:obj=ode@isco`, `nn-j0-ip@isco`.
    pub id: String,
    /// Network seed(s), comma-separated (the shipped files are seeds 1, 2, 3).
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub seed: Vec<u64>,
    /// Directory the weight files are written to (created if missing).
    #[arg(long, default_value = "weights")]
    pub out: PathBuf,
    /// Write the training reports as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(a: &TrainArgs) -> Result<()> {
    let sys = System::paper();
    let law = sys.vacuum();
    let (arm, window) = a.id.split_once('@').ok_or_else(|| {
        Error::domain(
            "id",
            &a.id,
            "a learned arm's bench id names its window: e.g. nn-j2-res:base=omega2@orbit",
        )
    })?;
    let rule = WindowRule::parse(window, &sys)?;
    if arm.contains("seed=") {
        return Err(Error::domain(
            "id",
            &a.id,
            "give the seed with --seed, not in the id",
        ));
    }
    // parse before anything is created or written
    if arm.starts_with(NnJ0::PREFIX) {
        let j = NnJ0Id::parse(arm, &sys, &rule)?;
        if j.off {
            return Err(Error::domain(
                "id",
                &a.id,
                "a network-off id has nothing to train",
            ));
        }
        return each_seed(
            a,
            |s| J0Config {
                seed: s,
                ..j.cfg.clone()
            },
            |c| c.file_name(),
            |c, p| j0::train(&sys, &law, c, &|st, n, l| p("step", st, n, l)),
            |r: &j0::J0Report| {
                format!(
                    "{:.1} s; held-out residual {:.3e}; one-window error {} (slope {:.2}); field error {:.2e}",
                    r.wall_s,
                    r.val_residual,
                    r.one_window
                        .iter()
                        .map(|(h, e)| format!("{e:.2e}@h={h:.4}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                    r.slope,
                    r.field_error
                )
            },
        );
    }
    if arm.starts_with(NnJ1::PREFIX) {
        let j = NnJ1Id::parse(arm, &sys, &rule)?;
        return each_seed(
            a,
            |s| J1NnConfig {
                seed: s,
                ..j.cfg.clone()
            },
            |c| c.file_name(),
            |c, p| j1::train(&sys, &law, c, &|st, n, l| p("step", st, n, l)),
            |r: &j1::J1NnReport| {
                format!(
                    "{:.1} s; held-out one-window error {:.3e} of the Taylor-5 remainder",
                    r.wall_s, r.val_rel_error
                )
            },
        );
    }
    if arm.starts_with(NnJ2k::PREFIX) {
        let j = NnJ2kId::parse(arm, &sys, &rule)?;
        return each_seed(
            a,
            |s| J2kNnConfig {
                seed: s,
                ..j.cfg.clone()
            },
            |c| c.file_name(),
            |c, p| j2k::train(&sys, &law, c, &|st, n, l| p("step", st, n, l)),
            |r: &j2k::J2kNnReport| {
                format!(
                    "{:.1} s; relative training residual {:.3e} (least squares on the same draw: {:.3e})",
                    r.wall_s, r.residual, r.residual_ls
                )
            },
        );
    }
    let nn = NnId::parse(arm, &sys, &rule)?;
    each_seed(
        a,
        |s| TrainConfig {
            seed: s,
            ..nn.cfg.clone()
        },
        |c| c.file_name(),
        |c, p| train::train(&sys, &law, c, p),
        |r: &train::TrainReport| {
            format!(
                "{:.1} s (data {:.1} s); held-out own-exponential loss {:.3e} (network off {:.3e}: fit to {:.2e} of the residual); nonlinearity {:.1e}; predicted secular dphi_E/dphi_L [rad]: off {:+.2e}/{:+.2e}, distilled {:+.2e}/{:+.2e}{}",
                r.wall_s,
                r.data_s,
                r.val_loss,
                r.val_loss_off,
                (r.val_loss / r.val_loss_off).sqrt(),
                r.nonlinearity,
                r.secular_off.0,
                r.secular_off.1,
                r.secular_plain.0,
                r.secular_plain.1,
                r.secular_tuned
                    .map(|(e, l)| format!(", secular-tuned {e:+.2e}/{l:+.2e}"))
                    .unwrap_or_default()
            )
        },
    )
}

/// Train every seed of `a` in turn: `cfg(seed)` the configuration, `name` its file name,
/// `train` the run (with a progress callback `(stage, step, steps, loss)`), `line` the
/// report's summary; each weight file is written atomically, then its line is printed.
/// Every output (each seed's weight file, the `--json` report) is checked before the first
/// seed trains: one naming another (`--json` onto a weight file, a seed given twice) is
/// refused, and so is an unwritable one.
fn each_seed<C, R: Serialize, W: Save>(
    a: &TrainArgs,
    cfg: impl Fn(u64) -> C,
    name: impl Fn(&C) -> String,
    train: impl Fn(&C, &(dyn Fn(&str, usize, usize, f64) + Sync)) -> Result<(W, R)>,
    line: impl Fn(&R) -> String,
) -> Result<()> {
    if a.seed.iter().any(|&s| s == 0) {
        return Err(Error::domain("--seed", "0", "seeds are positive integers"));
    }
    let weights: Vec<PathBuf> = a.seed.iter().map(|&s| a.out.join(name(&cfg(s)))).collect();
    let outputs: Vec<&Path> = weights
        .iter()
        .map(|p| p.as_path())
        .chain(a.json.as_deref())
        .collect();
    refuse_overwrite_inputs(&outputs, &[])?;
    check_output_dir(&a.out)?;
    if !a.out.is_dir() {
        std::fs::create_dir_all(&a.out)
            .map_err(|e| Error::msg(format!("cannot create --out {}: {e}", a.out.display())))?;
    }
    if let Some(p) = &a.json {
        check_writable(p)?;
    }
    for p in &weights {
        check_writable(p)?;
    }
    let mut reports = Vec::new();
    for (&seed, path) in a.seed.iter().zip(&weights) {
        let c = cfg(seed);
        let file = name(&c);
        let path: &Path = path;
        let progress = |stage: &str, step: usize, steps: usize, loss: f64| {
            if stage != "data" {
                errln!("  {file} seed {seed}: {stage} {step}/{steps}, loss {loss:.3e}");
            }
        };
        let (w, rep) = train(&c, &progress)?;
        w.save(path)?;
        outln!("{}: {}", path.display(), line(&rep))?;
        reports.push(serde_json::to_value(&rep).map_err(|e| Error::msg(e.to_string()))?);
    }
    if let Some(p) = &a.json {
        let v = serde_json::to_string_pretty(&reports).map_err(|e| Error::msg(e.to_string()))?;
        atomic_write(p, v.as_bytes())?;
    }
    Ok(())
}
