//! `sinfonia train ID --seed S`: train a learned arm's network from one-window force-law
//! solves and write its weight file (the shipped files in `weights/` are reproduced bit for
//! bit: same inputs, same bits, whatever the thread count).

use crate::error::{Error, Result};
use crate::maps::chain::WindowRule;
use crate::maps::nn::j2k::{self, NnJ2k, NnJ2kId};
use crate::maps::nn::{train, NnId};
use crate::maps::registry::ArmFamily;
use crate::outln;
use crate::output::{atomic_write, check_writable};
use crate::physics::system::System;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Learned arm as a bench id, e.g. `nn-j2-res:base=omega2,secular@orbit`,
    /// `nn-j2@isco`, `nn-j2-ladder@orbit` (the ladder trains across windows; its window
    /// only has to be one it covers).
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
    let j2k_id = match arm.starts_with(NnJ2k::PREFIX) {
        true => Some(NnJ2kId::parse(arm, &sys, &rule)?),
        false => None,
    };
    let nn = match &j2k_id {
        Some(_) => None,
        None => Some(NnId::parse(arm, &sys, &rule)?),
    };
    if a.seed.iter().any(|&s| s == 0) {
        return Err(Error::domain("--seed", "0", "seeds are positive integers"));
    }
    if let Some(p) = &a.json {
        check_writable(p)?;
    }
    if !a.out.is_dir() {
        std::fs::create_dir_all(&a.out)
            .map_err(|e| Error::msg(format!("cannot create --out {}: {e}", a.out.display())))?;
    }
    if let Some(j) = j2k_id {
        let mut reports = Vec::new();
        for &seed in &a.seed {
            let mut cfg = j.cfg.clone();
            cfg.seed = seed;
            let path = a.out.join(cfg.file_name());
            check_writable(&path)?;
            let name = cfg.file_name();
            let progress = |step: usize, steps: usize, loss: f64| {
                eprintln!("  {name} seed {seed}: step {step}/{steps}, loss {loss:.3e}");
            };
            let (w, rep) = j2k::train(&sys, &law, &cfg, &progress)?;
            w.save(&path)?;
            outln!(
                "{}: {:.1} s; relative training residual {:.3e} (least squares on the same draw: {:.3e})",
                path.display(),
                rep.wall_s,
                rep.residual,
                rep.residual_ls
            )?;
            reports.push(serde_json::to_value(&rep).map_err(|e| Error::msg(e.to_string()))?);
        }
        if let Some(p) = &a.json {
            let v =
                serde_json::to_string_pretty(&reports).map_err(|e| Error::msg(e.to_string()))?;
            atomic_write(p, v.as_bytes())?;
        }
        return Ok(());
    }
    let nn = nn.expect("parsed above");
    let mut reports = Vec::new();
    for &seed in &a.seed {
        let mut cfg = nn.cfg.clone();
        cfg.seed = seed;
        let path = a.out.join(cfg.file_name());
        check_writable(&path)?;
        let progress = |stage: &str, step: usize, steps: usize, loss: f64| {
            if stage != "data" {
                eprintln!(
                    "  {} seed {seed}: {stage} step {step}/{steps}, loss {loss:.3e}",
                    cfg.file_name()
                );
            }
        };
        let (w, rep) = train::train(&sys, &law, &cfg, &progress)?;
        w.save(&path)?;
        outln!(
            "{}: {:.1} s (data {:.1} s); held-out own-exponential loss {:.3e} (network off {:.3e}: fit to {:.2e} of the residual); nonlinearity {:.1e}; predicted secular dphi_E/dphi_L [rad]: off {:+.2e}/{:+.2e}, distilled {:+.2e}/{:+.2e}{}",
            path.display(),
            rep.wall_s,
            rep.data_s,
            rep.val_loss,
            rep.val_loss_off,
            (rep.val_loss / rep.val_loss_off).sqrt(),
            rep.nonlinearity,
            rep.secular_off.0,
            rep.secular_off.1,
            rep.secular_plain.0,
            rep.secular_plain.1,
            rep.secular_tuned
                .map(|(e, l)| format!(", secular-tuned {e:+.2e}/{l:+.2e}"))
                .unwrap_or_default()
        )?;
        reports.push(rep);
    }
    if let Some(p) = &a.json {
        let v = serde_json::to_string_pretty(&reports).map_err(|e| Error::msg(e.to_string()))?;
        atomic_write(p, v.as_bytes())?;
    }
    Ok(())
}
