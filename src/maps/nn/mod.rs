//! SINFONIA-J2, the learned Magnusian arms (paper Secs. 3.3–3.5, 4.3; SPEC 4).
//!
//! `PhiK_h(exp(V)(z))` with `V = V_base + A rho_theta` (the residual generator on a
//! network-free Magnus base: `exp1`, `omega2-1` as in the paper, `exp`, `omega2` converged,
//! ours) or `V = A rho_theta` (the whole generator learned, the paper's "unconstrained neural
//! Magnusian"), `rho_theta` a 3x64 tanh network of the rotational invariants ([`field`]).
//! The paper writes the whole generator as a Helmholtz split `J(grad S + rho)`; with `rho`
//! unconstrained that is the same function class as one free equivariant field, which is what
//! is learned here. Optional shell projection (`+proj`, targets on chi1's own arc) or the
//! angular-momentum projection alone (`+lzproj`).
//!
//! Ids: `nn-j2[:opts][+proj]`, `nn-j2-res[:opts][+proj|+lzproj]`, `nn-j2-ladder[:opts]`;
//! options `base=exp1|omega2-1|exp|omega2`, `secular` (the secular-aware fine-tune),
//! `seed=N`. The window comes from the bench id (`@isco`, `@orbit`; the ladder network any
//! window from T_isco to 4 orbits). Weights come from `$SINFONIA_WEIGHTS/NAME` when that
//! directory is set and holds the file, else from the files shipped in `weights/` (embedded
//! at build time); every file is checked against the key of the configuration the arm
//! expects, so a stale or foreign file is refused by name. `sinfonia train` reproduces a
//! shipped file bit for bit.
//!
//! The other learned families live beside it: [`j2k`] (SINFONIA-J2K: the dictionary by Adam,
//! an MLP encoder) and [`j1`] (SINFONIA-J1: the learned Taylor-5 remainder); they share the
//! weight files, the id helpers and `sinfonia train`.

pub mod field;
pub mod j0;
pub mod j1;
pub mod j2k;
pub mod secular;
pub mod train;

use crate::error::{Error, Result};
use crate::maps::chain::WindowRule;
use crate::maps::j2::{Arc as TargetArc, J2};
use crate::maps::registry::{ArmContext, ArmFamily, FitArm};
use crate::maps::WindowMap;
use crate::nn::weights::Weights;
use crate::physics::real::Real;
use crate::physics::system::{Drag, ForceLaw, System};
pub use field::ResidualField;
use std::sync::Arc;
pub use train::{Base, Kind, TrainConfig, TrainWindow};

mod shipped {
    include!(concat!(env!("OUT_DIR"), "/shipped_weights.rs"));
}

/// An id's parts: `(stem, options, +proj)` for `stem[:o1,o2,..][+proj]`.
pub(crate) fn id_parts(id: &str) -> (&str, Vec<&str>, bool) {
    let (body, proj) = match id.strip_suffix("+proj") {
        Some(b) => (b, true),
        None => (id, false),
    };
    let (stem, opts) = body.split_once(':').unwrap_or((body, ""));
    (
        stem,
        opts.split(',').filter(|o| !o.is_empty()).collect(),
        proj,
    )
}

/// The value of a `seed=N` option (N >= 1).
pub(crate) fn seed_option(v: &str, opt: &str, id: &str) -> Result<u64> {
    v.parse::<u64>().ok().filter(|&s| s >= 1).ok_or_else(|| {
        Error::domain(
            "arm option",
            format!("{opt:?} in {id:?}"),
            "seed=N with N a positive integer",
        )
    })
}

/// Refuse a window other than T_isco for an arm trained there.
pub(crate) fn require_isco(id: &str, sys: &System, rule: &WindowRule, what: &str) -> Result<()> {
    match *rule {
        WindowRule::Fixed(h) if (h - sys.t_isco).abs() <= 1e-12 * sys.t_isco => Ok(()),
        _ => Err(Error::domain(
            "window",
            format!("{id}@{}", rule.label(sys)),
            &format!("{what} is trained for @isco"),
        )),
    }
}

/// The names of the shipped weight files.
pub fn shipped_names() -> Vec<&'static str> {
    shipped::SHIPPED.iter().map(|(n, _)| *n).collect()
}

/// Projection after the map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Proj {
    None,
    Shell,
    Lz,
}

/// A parsed learned-arm id.
#[derive(Clone, Debug, PartialEq)]
pub struct NnId {
    pub cfg: TrainConfig,
    pub proj: Proj,
    /// Whether `seed=` was given (a bench id without it runs seeds 1, 2, 3).
    pub seeded: bool,
}

impl NnId {
    /// Parse `id` for a window rule.
    pub fn parse(id: &str, sys: &System, rule: &WindowRule) -> Result<NnId> {
        let (body, proj) = if let Some(b) = id.strip_suffix("+lzproj") {
            (b, Proj::Lz)
        } else if let Some(b) = id.strip_suffix("+proj") {
            (b, Proj::Shell)
        } else {
            (id, Proj::None)
        };
        let (stem, opts) = body.split_once(':').unwrap_or((body, ""));
        let kind = match stem {
            "nn-j2" => Kind::Whole,
            "nn-j2-res" | "nn-j2-ladder" => Kind::Residual,
            _ => {
                return Err(Error::domain(
                    "arm",
                    id,
                    &format!("unknown learned arm; known: {}", NnJ2::IDS),
                ))
            }
        };
        let ladder = stem == "nn-j2-ladder";
        let mut base = Base::Exp1;
        let mut secular = false;
        let mut seed = 1;
        let mut seeded = false;
        if body.contains(':') && opts.split(',').any(|o| o.is_empty()) {
            return Err(Error::domain(
                "arm",
                format!("{id:?}"),
                "an empty option after ':' or ',' (e.g. nn-j2-res:base=omega2,secular,seed=2)",
            ));
        }
        for o in opts.split(',').filter(|o| !o.is_empty()) {
            let bad = |why: &str| Error::domain("arm option", format!("{o:?} in {id:?}"), why);
            match o.split_once('=') {
                Some(("base", b)) if kind == Kind::Residual => {
                    base = Base::parse(b)
                        .ok_or_else(|| bad("base is one of exp1, omega2-1, exp, omega2"))?
                }
                Some(("seed", s)) => {
                    seed = s
                        .parse::<u64>()
                        .ok()
                        .filter(|&s| s >= 1)
                        .ok_or_else(|| bad("seed=N with N a positive integer"))?;
                    seeded = true;
                }
                None if o == "secular" => secular = true,
                _ => {
                    return Err(bad(if kind == Kind::Whole {
                        "nn-j2 takes seed=N"
                    } else if ladder {
                        "nn-j2-ladder takes base=B, secular and seed=N"
                    } else {
                        "options are base=B, secular and seed=N"
                    }))
                }
            }
        }
        if proj == Proj::Lz && kind == Kind::Whole {
            return Err(Error::domain("arm", id, "+lzproj is for nn-j2-res"));
        }
        if ladder && proj != Proj::None {
            return Err(Error::domain("arm", id, "nn-j2-ladder takes no projection"));
        }
        let window = if ladder {
            TrainWindow::Ladder
        } else {
            match *rule {
                WindowRule::Fixed(h) if (h - sys.t_isco).abs() <= 1e-12 * sys.t_isco => {
                    TrainWindow::Isco
                }
                WindowRule::Orbits(k) if k == 1.0 => TrainWindow::Orbit,
                _ => {
                    return Err(Error::domain(
                        "window",
                        format!("{id}@{}", rule.label(sys)),
                        "learned J2 networks are trained for @isco and @orbit (nn-j2-ladder: any window from T_isco to 4 orbits)",
                    ))
                }
            }
        };
        if ladder {
            // trained from T_isco to 4 orbits of any annulus state: a fixed window may not
            // exceed 4 orbits at the annulus' inner radius
            let r_lo = crate::maps::j2k::Annulus::default().r_lo;
            let ok = match *rule {
                WindowRule::Fixed(h) => {
                    h >= sys.t_isco * (1.0 - 1e-12)
                        && h <= 4.0 * std::f64::consts::TAU * r_lo.powf(1.5)
                }
                WindowRule::Orbits(k) => k <= 4.0 + 1e-12 && k > 0.0,
            };
            if !ok {
                return Err(Error::domain(
                    "window",
                    format!("{id}@{}", rule.label(sys)),
                    "the ladder network is trained from T_isco to 4 orbits",
                ));
            }
        }
        let cfg = TrainConfig::new(kind, base, window, secular, seed);
        Ok(NnId { cfg, proj, seeded })
    }

    /// The same id with `seed=N` (for a bench row's three seeds).
    pub fn with_seed(id: &str, seed: u64) -> String {
        let (body, suffix) = if let Some(b) = id.strip_suffix("+lzproj") {
            (b, "+lzproj")
        } else if let Some(b) = id.strip_suffix("+proj") {
            (b, "+proj")
        } else {
            (id, "")
        };
        let sep = if body.contains(':') { ',' } else { ':' };
        format!("{body}{sep}seed={seed}{suffix}")
    }

    /// The network-off id: the same map without its field.
    pub fn network_off(&self) -> String {
        let base = match self.cfg.kind {
            Kind::Whole => "j2-v0".to_string(),
            Kind::Residual => self.cfg.base.j2_id(),
        };
        match self.proj {
            Proj::None => base,
            Proj::Shell => format!("{base}+proj"),
            Proj::Lz => format!("{base}+lzproj"),
        }
    }
}

/// Load the weights of `cfg`: `$SINFONIA_WEIGHTS/NAME` if present, else the shipped file.
pub fn load_weights(sys: &System, law: &ForceLaw<f64>, cfg: &TrainConfig) -> Result<Weights> {
    load_named(&cfg.file_name(), &cfg.key(sys, law))
}

/// Load the weight file `name` under `key`: `$SINFONIA_WEIGHTS/NAME` if present, else the
/// shipped file.
pub fn load_named(name: &str, key: &str) -> Result<Weights> {
    let (bytes, what) = named_bytes(name)?;
    Weights::from_bytes_keyed(&bytes, &what, key)
}

/// The bytes of weight file `name` (`$SINFONIA_WEIGHTS/NAME` if present, else the shipped
/// file) and how errors name it.
pub fn named_bytes(name: &str) -> Result<(std::borrow::Cow<'static, [u8]>, String)> {
    if let Some(dir) = std::env::var_os("SINFONIA_WEIGHTS").filter(|d| !d.is_empty()) {
        let p = std::path::Path::new(&dir).join(name);
        if p.exists() {
            let what = p.display().to_string();
            let b =
                std::fs::read(&p).map_err(|e| Error::msg(format!("cannot read {what}: {e}")))?;
            return Ok((b.into(), what));
        }
    }
    match shipped::SHIPPED.iter().find(|(n, _)| *n == name) {
        Some((_, bytes)) => Ok(((*bytes).into(), format!("shipped weights/{name}"))),
        None => Err(Error::msg(format!(
            "no weights for this learned arm: {name} is not shipped (and not in $SINFONIA_WEIGHTS); train it with `sinfonia train` (see README)"
        ))),
    }
}

/// The network-off id of a learned arm id (`nn-j0*`, `nn-j1*`, `nn-j2*` or `nn-j2k*`) on
/// `rule`.
pub fn network_off_id(arm: &str, sys: &System, rule: &WindowRule) -> Result<String> {
    if arm.starts_with(j0::NnJ0::PREFIX) {
        Ok(j0::NnJ0Id::parse(arm, sys, rule)?.network_off())
    } else if arm.starts_with(j2k::NnJ2k::PREFIX) {
        Ok(j2k::NnJ2kId::parse(arm, sys, rule)?.network_off())
    } else if arm.starts_with(j1::NnJ1::PREFIX) {
        Ok(j1::NnJ1Id::parse(arm, sys, rule)?.network_off())
    } else {
        Ok(NnId::parse(arm, sys, rule)?.network_off())
    }
}

/// A learned J2 arm: the J2 map with its trained field.
#[derive(Clone, Debug)]
pub struct NnJ2 {
    pub id: String,
    pub nn: NnId,
    pub map: J2<f64>,
}

impl NnJ2 {
    pub fn from_id(id: &str, sys: &System, law: &ForceLaw<f64>, rule: &WindowRule) -> Result<NnJ2> {
        let nn = NnId::parse(id, sys, rule)?;
        let w = load_weights(sys, law, &nn.cfg)?;
        let field = ResidualField::from_weights(&w)?;
        let mut map = nn.cfg.base_map(law)?;
        map.residual = Some(Arc::new(field));
        if nn.proj != Proj::None {
            map.proj = Some(TargetArc::Own);
            map.lz_only = nn.proj == Proj::Lz;
        }
        Ok(NnJ2 {
            id: id.to_string(),
            nn,
            map,
        })
    }
}

impl WindowMap<f64> for NnJ2 {
    fn id(&self) -> String {
        self.id.clone()
    }
    fn step(&self, z: &[f64; 4], h: f64) -> Result<[f64; 4]> {
        self.map.step(z, h)
    }
}

impl ArmFamily for NnJ2 {
    const PREFIX: &'static str = "nn-j2";
    const IDS: &'static str = "nn-j2[+proj], nn-j2-res[:base=B,secular][+proj|+lzproj], nn-j2-ladder[:base=B,secular] (learned: seed=N among the options)";
    fn parse_id(id: &str, cx: &ArmContext<'_>) -> Result<Self> {
        NnJ2::from_id(id, cx.sys, cx.law, cx.rule)
    }
}

impl FitArm for NnJ2 {
    type Lifted<T: Real> = J2<T>;
    fn law(&self) -> ForceLaw<f64> {
        self.map.law
    }
    fn lift_with<T: Real>(&self, drag: Option<Drag<T>>, eps: Option<T>) -> Result<J2<T>> {
        self.map.lift_with(drag, eps)
    }
}
