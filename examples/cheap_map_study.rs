//! Issue 31.3 feasibility: how much of j2-exp@orbit's chained phase error a per-window
//! correction that depends on the semi-major axis alone removes. The correction is the
//! interaction-picture endpoint's defect `W_true(z, h) - u_map(z, h)` on a quasi-circular
//! panel, in the frame of z, fitted per component by a polynomial in ln a.
use sinfonia::bench::scoring::score;
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::j2::J2;
use sinfonia::maps::nn::secular::Panel;
use sinfonia::maps::nn::train::w_true;
use sinfonia::physics::kepler::flow_f64;
use sinfonia::physics::system::{semi_major, State, System};

fn frame(z: &State) -> ([f64; 2], [f64; 2]) {
    let r = (z[0] * z[0] + z[1] * z[1]).sqrt();
    let q = [z[0] / r, z[1] / r];
    (q, [-q[1], q[0]])
}

fn components(z: &State, d: &State) -> [f64; 4] {
    let (q, t) = frame(z);
    [
        d[0] * q[0] + d[1] * q[1],
        d[0] * t[0] + d[1] * t[1],
        d[2] * q[0] + d[3] * q[1],
        d[2] * t[0] + d[3] * t[1],
    ]
}

fn main() -> sinfonia::error::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let k: f64 = args.get(1).map_or(1.0, |s| s.parse().unwrap());
    let deg: usize = args.get(2).map_or(6, |s| s.parse().unwrap());
    let arm = args.get(3).cloned().unwrap_or_else(|| "j2-exp".into());
    let sys = System::paper();
    let law = sys.vacuum();
    let t_end = sys.t_end(0.9);
    let rule = WindowRule::Orbits(k);
    let m = J2::from_id(&arm, law)?;
    let t0 = std::time::Instant::now();
    let panel = Panel::new(&sys, 0.95, 96, |z| rule.h(z), |z, h| w_true(&law, z, h))?;
    let mut xs = vec![];
    let mut ds = vec![];
    for ((z, &h), wt) in panel.z.iter().zip(&panel.h).zip(&panel.w_true) {
        let u = m.ip_endpoint(z, h)?;
        let d = [wt[0] - u[0], wt[1] - u[1], wt[2] - u[2], wt[3] - u[3]];
        xs.push(semi_major(z).ln());
        ds.push(components(z, &d));
    }
    eprintln!("panel {:.2} s", t0.elapsed().as_secs_f64());
    let (lo, hi) = (
        xs.iter().cloned().fold(f64::MAX, f64::min),
        xs.iter().cloned().fold(f64::MIN, f64::max),
    );
    let xn = |x: f64| 2.0 * (x - lo) / (hi - lo) - 1.0;
    // least squares per component (Chebyshev basis)
    let basis = |x: f64| -> Vec<f64> {
        let u = xn(x);
        let mut b = vec![1.0, u];
        while b.len() < deg + 1 {
            let n = b.len();
            b.push(2.0 * u * b[n - 1] - b[n - 2]);
        }
        b.truncate(deg + 1);
        b
    };
    let a = nalgebra::DMatrix::from_fn(xs.len(), deg + 1, |i, j| basis(xs[i])[j]);
    let svd = a.clone().svd(true, true);
    let mut coef = vec![];
    for c in 0..4 {
        let y = nalgebra::DVector::from_fn(xs.len(), |i, _| ds[i][c]);
        let x = svd.solve(&y, 1e-14).unwrap();
        let fit = &a * &x;
        let scale = y.amax();
        let err = (fit - &y).amax();
        println!(
            "component {c}: |defect| up to {scale:.3e}, fit residual {err:.2e} ({:.1e} relative)",
            err / scale
        );
        coef.push(x);
    }
    let corr = |z: &State| -> [f64; 4] {
        let b = basis(semi_major(z).ln());
        let v: Vec<f64> = coef
            .iter()
            .map(|c| b.iter().zip(c.iter()).map(|(x, y)| x * y).sum())
            .collect();
        let (q, t) = frame(z);
        [
            v[0] * q[0] + v[1] * t[0],
            v[0] * q[1] + v[1] * t[1],
            v[2] * q[0] + v[3] * t[0],
            v[2] * q[1] + v[3] * t[1],
        ]
    };
    let truth = Truth::solve(&sys, &law, t_end, 1e-14)?;
    let plain = chain::run(&m, &rule, &sys, &sys.z0(), t_end, |_, w, _| Ok(*w))?;
    let p = score(&sys, &plain.t, &plain.z, &truth, 0.9)?.dphi_rad;
    let corrected = chain::run(&m, &rule, &sys, &sys.z0(), t_end, |z, w, h| {
        let u = flow_f64(w, -h)?;
        let d = corr(z);
        flow_f64(&[u[0] + d[0], u[1] + d[1], u[2] + d[2], u[3] + d[3]], h)
    })?;
    let q = score(&sys, &corrected.t, &corrected.z, &truth, 0.9)?.dphi_rad;
    println!(
        "{arm}@{k}orbit deg {deg}: plain {p:.3e} rad, corrected {q:.3e} rad ({} windows)",
        plain.windows()
    );
    Ok(())
}
