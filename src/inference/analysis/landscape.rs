//! The residual landscape (SPEC 5): the endpoint RMS over a (kappa, p) grid, by cells (so
//! that shards can compute parts of it), with its minimum.

use crate::inference::analysis::prepare::data_fn;
use crate::inference::data::history::PhaseHistory;
use crate::inference::model::forward::Forward;
use crate::inference::model::rates::{PowerLaw, Rate};
use rayon::prelude::*;
use serde::Serialize;

/// RMS residual over a (kappa, p) grid: `rms[ip][ik]`.
#[derive(Clone, Debug, Serialize)]
pub struct Landscape {
    pub kappa: Vec<f64>,
    pub p: Vec<f64>,
    pub rms: Vec<Vec<f64>>,
}

impl Landscape {
    /// CSV with header `kappa,p,rms_rad,status`.
    pub fn to_csv(&self) -> String {
        // a grid point where the model lost the orbit has no RMS: an empty field and the
        // status `lost`, never a NaN in the numbers
        let mut s = String::from("kappa,p,rms_rad,status\n");
        for (ip, p) in self.p.iter().enumerate() {
            for (ik, k) in self.kappa.iter().enumerate() {
                let r = self.rms[ip][ik];
                if r.is_finite() {
                    s.push_str(&format!("{k:e},{p},{r:e},ok\n"));
                } else {
                    s.push_str(&format!("{k:e},{p},,lost\n"));
                }
            }
        }
        s
    }
    /// The grid minimum `(kappa, p, rms)`.
    pub fn minimum(&self) -> (f64, f64, f64) {
        let mut best = (f64::NAN, f64::NAN, f64::INFINITY);
        for (ip, p) in self.p.iter().enumerate() {
            for (ik, k) in self.kappa.iter().enumerate() {
                if self.rms[ip][ik] < best.2 {
                    best = (*k, *p, self.rms[ip][ik]);
                }
            }
        }
        best
    }
}

/// The landscape's axes: log-spaced kappa and linear p, each ending exactly on its bounds.
pub fn landscape_axes(kappa: [f64; 2], p: [f64; 2], grid: [usize; 2]) -> (Vec<f64>, Vec<f64>) {
    let [nk, np] = grid;
    let ks: Vec<f64> = (0..nk)
        .map(|i| match i {
            0 => kappa[0],
            i if i == nk - 1 => kappa[1],
            i => {
                (kappa[0].ln() + (kappa[1].ln() - kappa[0].ln()) * i as f64 / (nk - 1) as f64).exp()
            }
        })
        .collect();
    let ps: Vec<f64> = (0..np)
        .map(|i| match i {
            0 => p[0],
            i if i == np - 1 => p[1],
            i => p[0] + (p[1] - p[0]) * i as f64 / (np - 1) as f64,
        })
        .collect();
    (ks, ps)
}

/// The RMS residual at the landscape's cells `c = ip * n_kappa + ik` (NaN where the model
/// lost the orbit), in parallel, in the order given: each cell's value depends on the cell
/// alone, so a landscape computed in shards of cells is the one computed whole.
pub fn landscape_cells(
    fwd: &Forward,
    data: &PhaseHistory,
    ks: &[f64],
    ps: &[f64],
    cells: &[usize],
    tick: &(dyn Fn() + Sync),
) -> Vec<f64> {
    let nk = ks.len();
    let mut pl = fwd.clone();
    pl.rate = Rate::PowerLaw;
    let fwd = &pl;
    let d = data_fn(data);
    cells
        .par_iter()
        .map(|&c| {
            let (ip, ik) = (c / nk, c % nk);
            let r = fwd
                .residuals::<f64>(Some(&PowerLaw::theta(ks[ik], ps[ip])), &d)
                .map(|r| r.rms())
                .unwrap_or(f64::NAN);
            tick();
            r
        })
        .collect()
}

/// Evaluate the residual landscape in parallel (rows of p in order: deterministic).
pub fn landscape(
    fwd: &Forward,
    data: &PhaseHistory,
    kappa: [f64; 2],
    p: [f64; 2],
    grid: [usize; 2],
    tick: &(dyn Fn() + Sync),
) -> Landscape {
    let [nk, np] = grid;
    let (ks, ps) = landscape_axes(kappa, p, grid);
    let cells: Vec<usize> = (0..nk * np).collect();
    let vals = landscape_cells(fwd, data, &ks, &ps, &cells, tick);
    let rms = (0..np)
        .map(|ip| vals[ip * nk..(ip + 1) * nk].to_vec())
        .collect();
    Landscape {
        kappa: ks,
        p: ps,
        rms,
    }
}
