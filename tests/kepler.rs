//! The exact Kepler flow `PhiK_h` (issue 3, deliverable 1): for any window (a fraction of an
//! orbit up to several orbits, negative h), near-circular, eccentric (e up to 0.9) and
//! hyperbolic states: reversibility, conservation of E and L, symplecticity of the Jacobian,
//! agreement with a DOP853 solve over 100 orbits, the Jacobian against central finite
//! differences, the pull-back identity and derivatives through nested dual numbers.
//! Run with `cargo test --release --test kepler -- --nocapture` to see the measured numbers.

mod common;
use common::maxdiff;
use nalgebra::{Matrix4, Vector4};
use sinfonia::integrators::dop853::{self, Options};
use sinfonia::physics::kepler::{flow, flow_dir, flow_f64, jacobian, pullback, symplectic_j};
use sinfonia::physics::real::{Dual, Dual64};
use sinfonia::physics::system::{ang_mom, energy, ForceLaw, State, System};
use std::f64::consts::PI;

const EPS: f64 = f64::EPSILON;

/// State from orbital elements: semi-major axis `a` (< 0 for hyperbolae), eccentricity `e`,
/// true anomaly `f`, argument of periapsis `w` (mu = 1, prograde).
fn from_elements(a: f64, e: f64, f: f64, w: f64) -> State {
    let p = a * (1.0 - e * e);
    assert!(p > 0.0 && 1.0 + e * f.cos() > 0.0);
    let r = p / (1.0 + e * f.cos());
    let vr = e * f.sin() / p.sqrt();
    let vt = (1.0 + e * f.cos()) / p.sqrt();
    let th = f + w;
    let (s, c) = th.sin_cos();
    [r * c, r * s, vr * c - vt * s, vr * s + vt * c]
}

/// Test states with a name and a time scale (the period, or 2 pi |a|^1.5 when unbound).
fn states() -> Vec<(&'static str, State, f64)> {
    let sys = System::paper();
    let mut out = vec![("paper z0", sys.z0(), 0.0)];
    out.push(("e=0.5", from_elements(1.0, 0.5, 2.0, 0.3), 0.0));
    out.push(("e=0.9 near peri", from_elements(1.0, 0.9, 0.1, 1.0), 0.0));
    out.push(("e=0.9 apo", from_elements(0.6, 0.9, 3.0, -0.5), 0.0));
    out.push(("hyperbolic e=1.5", from_elements(-1.0, 1.5, -1.0, 0.2), 0.0));
    out.push(("hyperbolic e=3", from_elements(-0.5, 3.0, 0.5, 2.0), 0.0));
    for s in out.iter_mut() {
        let a = -0.5 / energy(&s.1);
        s.2 = 2.0 * PI * a.abs().powf(1.5);
    }
    out
}

/// Windows in units of the state's time scale: fractions of an orbit up to several orbits,
/// negative included.
const WINDOWS: [f64; 8] = [0.013, 0.25, 0.5, 1.0, 3.7, -0.37, -2.2, 6.0];

/// Periapsis distance `L^2 / (1 + e)`: the length scale of the most sensitive part of the
/// orbit, which sets the finite-difference steps.
fn r_peri(z: &State) -> f64 {
    let (e, l) = (energy(z), ang_mom(z));
    let ecc = (1.0 + 2.0 * e * l * l).max(0.0).sqrt();
    l * l / (1.0 + ecc)
}

fn maxabs(a: &State) -> f64 {
    a.iter().fold(0.0, |m, x| m.max(x.abs()))
}

#[test]
fn reversible_and_conserves_energy_and_angular_momentum() {
    // Rounding floors: E = v^2/2 - 1/r is a difference of terms of size v^2/2 + 1/r, so its
    // rounding is a few eps times that scale; L likewise with |x py| + |y px|. The flow's
    // output carries ~eps relative rounding per component amplified by the conditioning of the
    // map, |M| (the shear of the phase over several orbits). Reversibility: PhiK_{-h} o PhiK_h
    // is the identity to eps |M| |z| (the backward map's |M^-1| = |M| since M is symplectic).
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for (name, z, t) in states() {
        for k in WINDOWS {
            let h = k * t;
            let (w, m) = jacobian(&z, h).unwrap();
            let escale = 0.5 * (w[2] * w[2] + w[3] * w[3]) + 1.0 / w[0].hypot(w[1]);
            let lscale = (w[0] * w[3]).abs() + (w[1] * w[2]).abs();
            let de = (energy(&w) - energy(&z)).abs() / (EPS * escale);
            let dl = (ang_mom(&w) - ang_mom(&z)).abs() / (EPS * lscale);
            let back = flow_f64(&w, -h).unwrap();
            let mnorm = m.abs().max();
            let rev = maxdiff(&back, &z) / (EPS * (1.0 + mnorm) * maxabs(&z).max(maxabs(&w)));
            worst = (worst.0.max(de), worst.1.max(dl), worst.2.max(rev));
            assert!(
                de < 64.0,
                "{name} h={h}: dE = {de:.1} eps (scale {escale:.2})"
            );
            assert!(dl < 64.0, "{name} h={h}: dL = {dl:.1} eps");
            assert!(
                rev < 64.0,
                "{name} h={h}: |back - z| = {rev:.1} eps |M|, |M| = {mnorm:.1}"
            );
        }
    }
    eprintln!(
        "Kepler flow, worst over 6 states x 8 windows (units of eps x scale): dE {:.1}, dL {:.1}, reversibility {:.1} (x |M|)",
        worst.0, worst.1, worst.2
    );
}

#[test]
fn composition_and_zero_window() {
    // PhiK_0 = id exactly; PhiK_a o PhiK_b = PhiK_{a+b} (a window split in two, signs mixed)
    for (name, z, t) in states() {
        assert_eq!(flow_f64(&z, 0.0).unwrap(), z, "{name}: h = 0");
        for (a, b) in [(0.3, 0.45), (2.5, -1.1), (-0.7, 4.2)] {
            let (a, b) = (a * t, b * t);
            let one = flow_f64(&z, a + b).unwrap();
            let two = flow_f64(&flow_f64(&z, a).unwrap(), b).unwrap();
            let (_, m) = jacobian(&z, a + b).unwrap();
            let tol = 64.0 * EPS * (1.0 + m.abs().max()) * maxabs(&z).max(maxabs(&one));
            let d = maxdiff(&one, &two);
            assert!(d < tol, "{name} {a}+{b}: {d:e} (tol {tol:e})");
        }
    }
}

/// `flow_dir` (one dual direction) is the Jacobian's product with the direction: the same
/// derivative by another route (one dual lane against four), so equal to a few ulp of
/// `|M| |v|`; and its primal is the f64 flow's, bit for bit.
#[test]
fn directional_derivative_is_the_jacobian_times_the_direction() {
    let v = [0.3, -0.7, 0.2, 0.5];
    for (name, z, t) in states() {
        for k in WINDOWS {
            let (w, m) = jacobian(&z, k * t).unwrap();
            let (wd, d) = flow_dir(&z, &v, k * t).unwrap();
            let want = m * Vector4::from(v);
            let scale = EPS * 64.0 * m.abs().max();
            for i in 0..4 {
                assert_eq!(wd[i].to_bits(), w[i].to_bits(), "{name}: primal {i}");
                assert!(
                    (d[i] - want[i]).abs() <= scale,
                    "{name} h={}: DPhi v [{i}] {} vs M v {}",
                    k * t,
                    d[i],
                    want[i]
                );
            }
        }
    }
}

#[test]
fn symplectic_jacobian() {
    // M^T J M = J. Each entry of M^T J M is a sum of products M_ki M_lj of size |M|^2 whose
    // exact sum is 0 or 1, so rounding leaves ~eps |M|^2; the AD derivative of the Newton
    // polish is exact to rounding as well.
    let j = symplectic_j();
    let mut worst = 0.0f64;
    for (name, z, t) in states() {
        for k in WINDOWS {
            let (_, m) = jacobian(&z, k * t).unwrap();
            let err = (m.transpose() * j * m - j).abs().max();
            let scale = EPS * (1.0 + m.abs().max().powi(2));
            worst = worst.max(err / scale);
            assert!(
                err < 256.0 * scale,
                "{name} h={}: |M^T J M - J| = {err:e}, |M| = {:.1}",
                k * t,
                m.abs().max()
            );
            // hence M^-1 = -J M^T J
            let inv = -j * m.transpose() * j;
            let id = (inv * m - Matrix4::identity()).abs().max();
            assert!(id < 256.0 * scale, "{name}: (-J M^T J) M - I = {id:e}");
        }
    }
    eprintln!("symplecticity: worst |M^T J M - J| = {worst:.1} eps (1 + |M|^2)");
}

#[test]
fn agrees_with_dop853_over_100_orbits() {
    // The pure Kepler problem by DOP853 at rtol 1e-13 (atol 1e-16) over 100 orbits. DOP853's
    // own accuracy at rtol 1e-13 is measured by the spread of its solves around that
    // tolerance, acc = max(|DOP(1e-12) - DOP(1e-13)|, |DOP(1e-13) - DOP(1e-14)|) (its global
    // error is roughly, not strictly, proportional to rtol: at e = 0.5 the 1e-12 and 1e-13
    // errors are of similar size). The exact flow must lie within 2 acc of DOP(1e-13), and
    // DOP(1e-14) must be closer to it than DOP(1e-13) (the solves converge to PhiK). A floor of
    // 1e-11 (rounding: eps per step as a random walk over ~1e5 steps, times the phase shear)
    // covers the case where DOP853's error is below rounding.
    let rhs = |_t: f64, z: &State| ForceLaw::none().rhs(z);
    let solve = |z: &State, t_end: f64, rtol: f64| {
        dop853::solve(
            rhs,
            0.0,
            z,
            t_end,
            &Options::new(rtol, 1e-3 * rtol),
            |_, _| Ok(()),
        )
        .unwrap()
        .z
    };
    let cases = [
        ("paper z0", System::paper().z0()),
        ("e=0.5", from_elements(1.0, 0.5, 2.0, 0.3)),
        ("e=0.9", from_elements(1.0, 0.9, 0.1, 1.0)),
    ];
    for (name, z) in cases {
        let a = -0.5 / energy(&z);
        let t_end = 100.0 * 2.0 * PI * a.powf(1.5) + 0.123;
        let exact = flow_f64(&z, t_end).unwrap();
        let d12 = solve(&z, t_end, 1e-12);
        let d13 = solve(&z, t_end, 1e-13);
        let d14 = solve(&z, t_end, 1e-14);
        let est = maxdiff(&d12, &d13).max(maxdiff(&d13, &d14));
        let (e13, e14) = (maxdiff(&exact, &d13), maxdiff(&exact, &d14));
        eprintln!(
            "{name}: 100 orbits, |PhiK - DOP853(1e-13)| = {e13:.2e}, (1e-14) = {e14:.2e}, DOP853 spread at 1e-13 = {est:.2e}"
        );
        assert!(
            e13 < 2.0 * est + 1e-11,
            "{name}: {e13:e} vs DOP853 accuracy {est:e}"
        );
        assert!(
            e14 < e13.max(1e-11),
            "{name}: rtol 1e-14 not closer ({e14:e} vs {e13:e})"
        );
        // and the exact flow keeps the start's energy to rounding, where DOP853 drifts
        let escale = 0.5 * (z[2] * z[2] + z[3] * z[3]) + 1.0 / z[0].hypot(z[1]);
        let (dk, dd) = (
            (energy(&exact) - energy(&z)).abs(),
            (energy(&d13) - energy(&z)).abs(),
        );
        eprintln!("    energy drift: PhiK {dk:.1e}, DOP853(1e-13) {dd:.1e}");
        // Rounding floor of the universal variables at large chi (~ 2 pi n sqrt(-2E) = 628
        // here): g = h - chi^3 c3 and z c3 - 1 are cancellations of terms of size |chi|, so
        // the endpoint carries ~eps |chi| absolute errors in g and chi (z c3 - 1), i.e. an
        // energy error ~eps |chi| escale (measured: 3e-14 near-circular, 9e-12 at e = 0.9 where
        // 1/(r r0) at periapsis amplifies it; DOP853 at 1e-13 drifts more in both).
        let chi = t_end * (-2.0 * energy(&z)).sqrt();
        assert!(dk < 16.0 * EPS * chi * escale, "{name}: energy {dk:e}");
    }
}

/// Central differences of the flow in component k with step d.
fn central(z: &State, h: f64, k: usize, d: f64) -> State {
    let (mut zp, mut zm) = (*z, *z);
    zp[k] += d;
    zm[k] -= d;
    let (fp, fm) = (flow_f64(&zp, h).unwrap(), flow_f64(&zm, h).unwrap());
    [
        (fp[0] - fm[0]) / (2.0 * d),
        (fp[1] - fm[1]) / (2.0 * d),
        (fp[2] - fm[2]) / (2.0 * d),
        (fp[3] - fm[3]) / (2.0 * d),
    ]
}

#[test]
fn jacobian_matches_central_finite_differences() {
    // Central differences have truncation error c d^2 (c = f'''/6) and rounding
    // ~eps |f| / d. The truncation term is measured, not assumed: FD(2d) - FD(d) = 3 c d^2,
    // so |FD(d) - M| <= |FD(2d) - FD(d)| / 3 + rounding. Tolerance: twice that (the c d^4
    // term and the rounding of the estimate itself), plus 8 eps (1 + |M|) |f| / d (the flow's
    // rounding is eps |f| amplified by its conditioning |M|). d = 2e-6 r_peri.
    let mut worst = 0.0f64;
    for (name, z, t) in states() {
        for k in [0.013, 0.5, 1.0, -2.2, 6.0] {
            let h = k * t;
            let (w, m) = jacobian(&z, h).unwrap();
            let d = 2e-6 * r_peri(&z);
            for col in 0..4 {
                let f1 = central(&z, h, col, d);
                let f2 = central(&z, h, col, 2.0 * d);
                for row in 0..4 {
                    let trunc = (f2[row] - f1[row]).abs() / 3.0;
                    let round = 8.0 * EPS * (1.0 + m.abs().max()) * maxabs(&w) / d;
                    let tol = 2.0 * trunc + round;
                    let err = (f1[row] - m[(row, col)]).abs();
                    worst = worst.max(err / tol);
                    assert!(
                        err <= tol,
                        "{name} h={h} M[{row},{col}] = {} vs FD {} (err {err:e}, tol {tol:e})",
                        m[(row, col)],
                        f1[row]
                    );
                }
            }
        }
    }
    eprintln!("Jacobian vs central FD: worst err/tol = {worst:.3}");
}

/// A non-trivial perturbation field: the paper's radiation reaction at eps = 1e-2 plus drag.
fn test_law() -> ForceLaw<f64> {
    ForceLaw {
        eps: 1e-2,
        ..ForceLaw::none()
    }
    .with_drag(3e-3, 1.0)
}

#[test]
fn pullback_is_inverse_jacobian_times_field() {
    // pullback(z, s, F) = M(s; z)^-1 F(PhiK_s(z)) = -J M^T J F (symplectic inverse of the AD
    // Jacobian) = M(-s; w) F(w) (the Jacobian of the backward flow at w = PhiK_s(z)), and, where
    // M is well conditioned (|M| < 1e3), the LU inverse of M. Tolerance: rounding eps |M|^2 |F|
    // for the products; the LU inverse loses a further cond(M) ~ |M|^2.
    let law = test_law();
    let j = symplectic_j();
    let mut worst = 0.0f64;
    for (name, z, t) in states() {
        for k in [0.013, 0.5, 1.0, -2.2, 3.7] {
            let s = k * t;
            let (w, m) = jacobian(&z, s).unwrap();
            let (wp, v) = pullback(&z, s, |q| law.field(q)).unwrap();
            let dw = maxdiff(&w, &wp);
            // the AD Jacobian's endpoint had one Newton polish more than the f64 flow's
            assert!(
                dw <= 16.0 * EPS * (1.0 + m.abs().max()) * maxabs(&w),
                "{name}: endpoint {dw:e}"
            );
            let f = Vector4::from(law.field(&w));
            let sympl = -j * m.transpose() * j * f;
            let back = jacobian(&w, -s).unwrap().1 * f;
            let inv = m.try_inverse().unwrap() * f;
            let mn = m.abs().max();
            let scale = EPS * (1.0 + mn).powi(2) * f.abs().max();
            for i in 0..4 {
                let e1 = (v[i] - sympl[i]).abs();
                let e2 = (v[i] - back[i]).abs();
                worst = worst.max(e1 / scale).max(e2 / scale);
                assert!(
                    e1 < 64.0 * scale,
                    "{name} s={s}: pullback vs -J M^T J F: {e1:e}"
                );
                assert!(
                    e2 < 64.0 * scale,
                    "{name} s={s}: pullback vs M(-s; w) F: {e2:e}"
                );
                if mn < 1e3 {
                    let e3 = (v[i] - inv[i]).abs();
                    let lu = 64.0 * scale * (1.0 + mn).powi(2);
                    assert!(e3 < lu, "{name} s={s}: pullback vs LU M^-1 F: {e3:e}");
                }
            }
        }
    }
    eprintln!("pullback vs -J M^T J F: worst {worst:.2} eps (1+|M|)^2 |F|");
}

type D2 = Dual<Dual64>;

fn lift2(z: &State) -> [D2; 4] {
    z.map(|x| Dual::from_re(Dual64::from_re(x)))
}

#[test]
fn derivatives_in_time_through_nested_duals() {
    // With h -> h + e1 + e2 (nested duals), the flow gives d/dh PhiK = (v, -q/r^3) at the
    // endpoint and d^2/dh^2 of the position = d/dh v = -q/r^3: exact derivatives, because the
    // Newton polish runs once per derivative order (T::NDERIV = 2 here).
    for (name, z, t) in states() {
        for k in [0.013, 0.5, 1.0, -2.2, 6.0] {
            let h = k * t;
            let hd: D2 = Dual::new(Dual64::new(h, 1.0), Dual64::new(1.0, 0.0));
            let out = flow(&lift2(&z), hd).unwrap();
            let w: State = out.map(|x| x.re.re);
            let f = ForceLaw::none().rhs(&w);
            let scale = maxabs(&f).max(1.0);
            for i in 0..4 {
                let d1a = out[i].eps.re;
                let d1b = out[i].re.eps;
                assert!(
                    (d1a - f[i]).abs() < 1e-11 * scale,
                    "{name} h={h}: d/dh[{i}] {d1a} vs {}",
                    f[i]
                );
                assert!(
                    (d1a - d1b).abs() < 1e-12 * scale,
                    "{name}: the two first derivatives differ"
                );
            }
            // d^2 q / dh^2 = acceleration = f[2..4]
            for i in 0..2 {
                let d2 = out[i].eps.eps;
                assert!(
                    (d2 - f[2 + i]).abs() < 1e-10 * scale,
                    "{name} h={h}: d2q/dh2[{i}] {d2} vs {}",
                    f[2 + i]
                );
            }
            // d^2 v / dh^2 = d/dh(-q/r^3) = -v/r^3 + 3 q (q.v)/r^5
            let r = w[0].hypot(w[1]);
            let qv = w[0] * w[2] + w[1] * w[3];
            for i in 0..2 {
                let exact = -w[2 + i] / r.powi(3) + 3.0 * w[i] * qv / r.powi(5);
                let d2 = out[2 + i].eps.eps;
                let sc = exact.abs().max(scale / r);
                assert!(
                    (d2 - exact).abs() < 1e-10 * sc,
                    "{name} h={h}: d2v/dh2[{i}] {d2} vs {exact}"
                );
            }
        }
    }
}

#[test]
fn second_derivatives_in_state_through_nested_duals() {
    // d^2 PhiK / dz_a dz_b from nested duals (a in the outer, b in the inner dual) against
    // central differences of the AD Jacobian, tolerance from the measured truncation term as
    // in the Jacobian test (d = 1e-6 r_peri; rounding 8 eps |M| (1 + |M|) / d); and symmetric in
    // (a, b).
    let mut worst = 0.0f64;
    for (name, z, t) in states() {
        for k in [0.25, 1.0, -2.2] {
            let h = k * t;
            let hess = |a: usize, b: usize| -> State {
                let mut zd = lift2(&z);
                zd[a].eps.re = 1.0;
                zd[b].re.eps = 1.0;
                let out = flow(&zd, Dual::from_re(Dual64::from_re(h))).unwrap();
                out.map(|x| x.eps.eps)
            };
            let dmj = |a: usize, d: f64| -> Matrix4<f64> {
                let (mut zp, mut zm) = (z, z);
                zp[a] += d;
                zm[a] -= d;
                (jacobian(&zp, h).unwrap().1 - jacobian(&zm, h).unwrap().1) / (2.0 * d)
            };
            let d = 1e-6 * r_peri(&z);
            let mn = jacobian(&z, h).unwrap().1.abs().max();
            for a in 0..4 {
                let f1 = dmj(a, d);
                let f2 = dmj(a, 2.0 * d);
                for b in 0..4 {
                    let hab = hess(a, b);
                    let hba = hess(b, a);
                    for i in 0..4 {
                        let sym = (hab[i] - hba[i]).abs();
                        assert!(
                            sym <= 1e-9 * (1.0 + hab[i].abs()),
                            "{name}: not symmetric {sym:e}"
                        );
                        let trunc = (f2[(i, b)] - f1[(i, b)]).abs() / 3.0;
                        let tol = 2.0 * trunc + 8.0 * EPS * mn * (1.0 + mn) / d;
                        let err = (hab[i] - f1[(i, b)]).abs();
                        worst = worst.max(err / tol);
                        assert!(
                            err <= tol,
                            "{name} h={h} d2[{i}]/dz{a}dz{b}: {} vs FD {} (tol {tol:e})",
                            hab[i],
                            f1[(i, b)]
                        );
                    }
                }
            }
        }
    }
    eprintln!("second derivatives vs FD of the Jacobian: worst err/tol = {worst:.3}");
}
