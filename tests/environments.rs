//! Environment forces (SPEC 7, issue 33 part 1): each model against its power-law limit, the
//! regularised Mach-1 band, the torque's sign, the disc edge, AD against finite differences,
//! a truth-level limit, and the spec / CLI parsing of injections. Each tolerance says where
//! it comes from; the measured figures are printed (`--nocapture`).

use sinfonia::cli::simulate::parse_force;
use sinfonia::inference::config::plan::DataPlan;
use sinfonia::inference::config::schema::FitSpec;
use sinfonia::integrators::truth::Truth;
use sinfonia::physics::environment::{
    edge_step, mach_i, Environment, Medium, Ostriker, DELTA_DEFAULT,
};
use sinfonia::physics::real::Dual64;
use sinfonia::physics::system::{ang_mom, energy, ForceLaw, System};

const EPS: f64 = f64::EPSILON;

/// A circular state of radius r (|v| = r^-1/2), rotated by angle th.
fn circle(r: f64, th: f64) -> [f64; 4] {
    let v = r.powf(-0.5);
    [r * th.cos(), r * th.sin(), -v * th.sin(), v * th.cos()]
}

fn env_only(e: Environment<f64>) -> ForceLaw<f64> {
    ForceLaw::none().with_env(e)
}

fn rel(a: [f64; 2], b: [f64; 2]) -> f64 {
    let n = b[0].hypot(b[1]);
    (a[0] - b[0]).hypot(a[1] - b[1]) / n
}

fn ostriker(a: f64, alpha: f64, c_s: f64, ln_lambda: f64) -> Ostriker {
    Ostriker {
        a,
        alpha,
        c_s,
        ln_lambda,
        delta: DELTA_DEFAULT,
    }
}

/// Subsonic friction vs the power law kappa = A/(3 c_s^3), p = alpha: the relative deviation
/// is J/(1/3) - 1 = 3/5 M^2 + 3/7 M^4 + ..., so dev / (3/5 M^2) - 1 = 5/7 M^2 + O(M^4);
/// allowed M^2 plus the rounding of the two accelerations (~8 eps) over 3/5 M^2. At M = 1e-9
/// the deviation itself must be rounding (< 8 eps).
#[test]
fn subsonic_friction_is_the_power_law_to_rounding_with_deviation_three_fifths_m2() {
    let (a, alpha) = (2e-3, 1.3);
    for &(r, th) in &[(1.0, 0.3), (0.6, 2.0), (0.2, -1.0)] {
        let z = circle(r, th);
        let speed = z[2].hypot(z[3]);
        for m in [0.3, 0.1, 1e-2, 1e-3, 1e-4] {
            let c_s = speed / m;
            let o = ostriker(a, alpha, c_s, 3.0);
            let (kappa, p) = o.subsonic_limit();
            let got = env_only(Environment::Ostriker(o)).accel(&z);
            let want = ForceLaw::none().with_drag(kappa, p).accel(&z);
            let dev = got[0] / want[0] - 1.0;
            let scaled = dev / (0.6 * m * m) - 1.0;
            eprintln!(
                "subsonic r = {r}, M = {m:e}: dev = {dev:.6e}, dev/(3/5 M^2) - 1 = {scaled:.3e}"
            );
            assert!((got[1] / want[1] - 1.0 - dev).abs() < 8.0 * EPS);
            assert!(
                scaled.abs() < m * m + 8.0 * EPS / (0.6 * m * m),
                "M = {m}: {scaled}"
            );
        }
        let c_s = speed / 1e-9;
        let o = ostriker(a, alpha, c_s, 3.0);
        let (kappa, p) = o.subsonic_limit();
        let got = env_only(Environment::Ostriker(o)).accel(&z);
        let want = ForceLaw::none().with_drag(kappa, p).accel(&z);
        assert!(rel(got, want) < 8.0 * EPS, "{got:?} vs {want:?}");
    }
}

/// Supersonic friction on a circular orbit vs `-A lnL r^-(alpha - 3/2) v`: relative deviation
/// 1/2 ln(1 - M^-2) / lnL = -M^-2/(2 lnL) (1 + M^-2/2 + ...), so dev / (-M^-2/(2 lnL)) - 1
/// is within M^-2, plus rounding (~16 eps, the extra powers) over the deviation.
#[test]
fn supersonic_friction_is_the_alpha_minus_three_halves_law_on_circles() {
    let (a, alpha, ll) = (1e-6, 2.0, 5.0);
    for &r in &[1.0, 0.5, 0.1] {
        let z = circle(r, 0.7);
        let speed = z[2].hypot(z[3]);
        for m in [3.0, 10.0, 100.0, 1e4] {
            let o = ostriker(a, alpha, speed / m, ll);
            let (kappa, p) = o.supersonic_limit();
            let got = env_only(Environment::Ostriker(o)).accel(&z);
            let want = ForceLaw::none().with_drag(kappa, p).accel(&z);
            let dev = got[0] / want[0] - 1.0;
            let pred = -1.0 / (2.0 * ll * m * m);
            let scaled = dev / pred - 1.0;
            eprintln!("supersonic r = {r}, M = {m:e}: dev = {dev:.6e} (pred {pred:.6e}), ratio - 1 = {scaled:.3e}");
            assert!(
                scaled.abs() < 1.0 / (m * m) + 16.0 * EPS / pred.abs(),
                "M = {m}: {scaled}"
            );
        }
    }
}

/// The regularised band: I continuous at 1 +- delta (jump below 1e-12 relative: the two
/// sides differ by one ulp step in M times the slope, ~1e-15, plus the direct form's ~12 eps),
/// linear inside, and I >= 0 and finite everywhere, including M = 1 and a small lnL whose
/// supersonic branch is negative just above the band.
#[test]
fn mach_band_is_continuous_linear_and_nonnegative() {
    for ll in [0.3, 1.0, 3.0, 15.0] {
        for delta in [0.01, DELTA_DEFAULT, 0.2] {
            for edge in [1.0 - delta, 1.0 + delta] {
                let (lo, hi) = (
                    mach_i(edge * (1.0 - 1e-15), ll, delta),
                    mach_i(edge * (1.0 + 1e-15), ll, delta),
                );
                let at = mach_i(edge, ll, delta);
                let scale = at.abs().max(1e-3);
                assert!(
                    (lo - at).abs() < 1e-12 * scale.max(1.0)
                        && (hi - at).abs() < 1e-12 * scale.max(1.0),
                    "lnL = {ll}, delta = {delta}, M = {edge}: {lo} {at} {hi}"
                );
            }
            // linear inside (where not clamped): the midpoint is the mean of the ends
            let (a, b) = (
                mach_i(1.0 - delta, ll, delta),
                mach_i(1.0 + delta, ll, delta),
            );
            if a > 0.0 && b > 0.0 {
                let mid = mach_i(1.0, ll, delta);
                assert!((mid - 0.5 * (a + b)).abs() < 1e-14 * (a + b));
            }
            for i in 0..=4000 {
                let m = 1e-3 + 5.0 * i as f64 / 4000.0;
                let v = mach_i(m, ll, delta);
                assert!(v.is_finite() && v >= 0.0, "M = {m}: I = {v}");
            }
        }
    }
    // lnL = 0.3: the supersonic branch at 1 + delta is 1/2 ln(1 - 1/1.1025) + 0.3 < 0: clamped
    assert_eq!(mach_i(1.0 + DELTA_DEFAULT, 0.3, DELTA_DEFAULT), 0.0);
    assert!(mach_i(1.0 - DELTA_DEFAULT, 0.3, DELTA_DEFAULT) > 0.0);
}

/// Eddington accretion is the p = 0 drag bit for bit (kappa exp(-0 ln r) = kappa), so the
/// truths agree exactly.
#[test]
fn eddington_accretion_is_exactly_the_p0_drag() {
    let sys = System::paper();
    let rate = 1e-8;
    let a = sys.vacuum().with_env(Environment::Eddington { rate });
    let b = sys.vacuum().with_drag(rate, 0.0);
    for z in [circle(1.0, 0.1), circle(0.3, 2.0), [0.9, 0.2, -0.1, 1.05]] {
        assert_eq!(a.accel(&z), b.accel(&z));
    }
    let t_end = 0.05 * sys.t_coal;
    let (ta, tb) = (
        Truth::solve(&sys, &a, t_end, 1e-13).unwrap(),
        Truth::solve(&sys, &b, t_end, 1e-13).unwrap(),
    );
    assert_eq!(ta.phase_at(t_end).unwrap(), tb.phase_at(t_end).unwrap());
}

/// Bondi–Hoyle accretion on circles is the power law kappa = B, p = alpha - 3/2 to rounding
/// (the two evaluate r^-alpha |v|^-3 and r^-(alpha-3/2) separately: ~16 eps).
#[test]
fn bondi_accretion_is_the_supersonic_scaling_on_circles() {
    let (b, alpha) = (3e-7, 1.7);
    for &r in &[1.0, 0.4, 0.07] {
        let z = circle(r, 1.1);
        let got = env_only(Environment::Bondi { b, alpha }).accel(&z);
        let want = ForceLaw::none().with_drag(b, alpha - 1.5).accel(&z);
        assert!(rel(got, want) < 16.0 * EPS, "r = {r}: {}", rel(got, want));
    }
}

/// The torque's fluxes on a circle equal the power law's (kappa = K, either sign) to rounding;
/// the disc constructor's exponent is beta + 2 gamma - 1/2.
#[test]
fn torque_fluxes_on_circles_equal_the_power_law_sign_included() {
    assert_eq!(
        Environment::torque_disc(2e-8, 0.5, 0.25),
        Environment::Torque { k: 2e-8, p: 0.5 }
    );
    for k in [3e-8, -3e-8] {
        for &(r, p) in &[(1.0, 1.0), (0.5, -0.5), (0.1, 2.5)] {
            let z = circle(r, 0.4);
            let (e1, l1) = env_only(Environment::Torque { k, p }).fluxes(&z);
            let (e2, l2) = ForceLaw::none().with_drag(k, p).fluxes(&z);
            assert!((e1 / e2 - 1.0).abs() < 16.0 * EPS, "{e1} vs {e2}");
            assert!((l1 / l2 - 1.0).abs() < 16.0 * EPS, "{l1} vs {l2}");
            assert_eq!(e1.signum(), -k.signum());
        }
    }
}

/// Over a short DOP853 integration (Kepler plus the torque alone, t = 100, about 16 orbits
/// at r = 1) a negative K raises E and L and a positive one lowers them, at the circular
/// rates dE/dt = -K r^-(p+1), dL/dt = -K r^(1/2 - p): |Delta / (rate t) - 1| < 2e-3 (the
/// orbit's r drifts by 2 |Delta E| ~ 2e-4 over the run, changing the rate by (p+1) times that).
#[test]
fn torque_sign_sets_the_migration_direction() {
    let sys = System::paper();
    let z0 = circle(1.0, 0.0);
    let (e0, l0) = (energy(&z0), ang_mom(&z0));
    let t = 100.0;
    for k in [-1e-6, 1e-6] {
        let law = env_only(Environment::Torque { k, p: 1.0 });
        let tr = Truth::solve_from(&sys, &law, &z0, t, 1e-12).unwrap();
        let z = tr.state_at(t).unwrap();
        let (de, dl) = (energy(&z) - e0, ang_mom(&z) - l0);
        let (re, rl) = (de / (-k * t), dl / (-k * t));
        eprintln!("torque K = {k:e}: dE = {de:.6e}, dL = {dl:.6e}, ratios {re:.6} {rl:.6}");
        assert_eq!(de.signum(), -k.signum());
        assert_eq!(dl.signum(), -k.signum());
        assert!(
            (re - 1.0).abs() < 2e-3 && (rl - 1.0).abs() < 2e-3,
            "{re} {rl}"
        );
    }
}

/// The edge's step: S(r_edge) = 1/2 exactly, 1 - S = e^-2u outside (S == 1 in f64 for
/// u > 19), S = e^2u inside; it is 1/2 (1 + tanh u) to rounding.
#[test]
fn edge_step_values() {
    let (re, w) = (0.5, 0.02);
    assert_eq!(edge_step(re, re, w), 0.5);
    assert_eq!(edge_step(re + 20.0 * w, re, w), 1.0);
    let inside = edge_step(re - 10.0 * w, re, w);
    assert!((inside / (-20.0f64).exp() - 1.0).abs() < 1e-8, "{inside}");
    for u in [-3.0, -0.5, 0.1, 2.0] {
        let s = edge_step(re + u * w, re, w);
        assert!((s - 0.5 * (1.0 + f64::tanh(u))).abs() < 4.0 * EPS);
    }
}

/// Physical checks of the edge along the truth. (a) An edge far inside the span (r_edge =
/// 0.3, w = 0.01; the span ends at r = 0.562, u >= 26 so S == 1 in f64): the same history as
/// the plain drag, bit for bit. (b) An edge outside the start (r_edge = 2, w = 0.05: S <
/// e^-40 over the span): the vacuum history to within 1e-8 rad (the force is 1e-17 of the
/// drag; what remains is step-control rounding). (c) An edge mid-span (r_edge = 0.8): the
/// dephasing is strictly between none and the full drag's.
#[test]
fn edge_truths_match_the_drag_outside_and_the_vacuum_inside() {
    let sys = System::paper();
    let t_end = sys.t_end(0.9);
    let phase = |law: &ForceLaw<f64>| {
        Truth::solve(&sys, law, t_end, 1e-13)
            .unwrap()
            .phase_at(t_end)
            .unwrap()
    };
    let drag = Medium::PowerLaw {
        kappa: 3e-8,
        p: 1.0,
    };
    let edge = |r_edge, w| {
        sys.vacuum().with_env(Environment::Edge {
            inner: drag,
            r_edge,
            w,
        })
    };
    let vac = phase(&sys.vacuum());
    let full = phase(&sys.vacuum().with_drag(3e-8, 1.0));
    assert_eq!(phase(&edge(0.3, 0.01)), full);
    let outside = phase(&edge(2.0, 0.05));
    eprintln!(
        "edge outside the start: phase - vacuum = {:.3e} rad",
        outside - vac
    );
    assert!((outside - vac).abs() < 1e-8);
    let mid = phase(&edge(0.8, 0.02)) - vac;
    eprintln!(
        "edge at 0.8: dephasing {mid:.4} rad vs the full drag's {:.4}",
        full - vac
    );
    assert!(mid > 0.0 && mid < full - vac);
}

/// Forward-mode AD of the acceleration in every parameter of every kind against central
/// differences with h = 1e-6 |param|: agreement to 1e-6 of the largest component plus the
/// difference's rounding (see the tolerance below). States cover the
/// series, direct-subsonic, band and supersonic branches and the edge's transition.
#[test]
fn ad_derivatives_in_the_parameters_match_central_differences() {
    let z: [f64; 4] = [0.83, 0.21, -0.25, 1.02];
    let speed = z[2].hypot(z[3]);
    let mut cases: Vec<Environment<f64>> = Vec::new();
    for m in [0.2, 0.7, 1.0, 1.02, 4.0] {
        cases.push(Environment::Ostriker(Ostriker {
            a: 1e-6,
            alpha: 1.5,
            c_s: speed / m,
            ln_lambda: 3.0,
            delta: 0.05,
        }));
    }
    cases.push(Environment::Eddington { rate: 2e-8 });
    cases.push(Environment::Bondi {
        b: 2e-8,
        alpha: 1.2,
    });
    cases.push(Environment::Torque { k: -2e-8, p: 0.7 });
    cases.push(Environment::Edge {
        inner: Medium::PowerLaw {
            kappa: 3e-8,
            p: 1.0,
        },
        r_edge: 0.85,
        w: 0.03,
    });
    cases.push(Environment::Edge {
        inner: Medium::Ostriker(ostriker(1e-6, 1.0, speed / 0.5, 3.0)),
        r_edge: 0.9,
        w: 0.05,
    });
    let mut worst: f64 = 0.0;
    for env in cases {
        // the parameters are counted and picked by the order `map` visits them
        let count = std::cell::Cell::new(0usize);
        env.map(|x: f64| {
            count.set(count.get() + 1);
            x
        });
        for k in 0..count.get() {
            let idx = std::cell::Cell::new(0usize);
            let de = env.map(|x: f64| {
                let i = idx.get();
                idx.set(i + 1);
                Dual64::new(x, if i == k { 1.0 } else { 0.0 })
            });
            let zd = z.map(Dual64::from);
            let a = de.accel(&zd);
            let shifted = |s: f64| {
                let idx = std::cell::Cell::new(0usize);
                let e = env.map(|x: f64| {
                    let i = idx.get();
                    idx.set(i + 1);
                    if i == k {
                        x + s
                    } else {
                        x
                    }
                });
                e.accel(&z)
            };
            let p = {
                let (idx, v) = (std::cell::Cell::new(0usize), std::cell::Cell::new(0.0));
                env.map(|x: f64| {
                    if idx.get() == k {
                        v.set(x);
                    }
                    idx.set(idx.get() + 1);
                    x
                });
                v.get()
            };
            let h = 1e-6 * p.abs().max(1e-3);
            let (ap, am) = (shifted(h), shifted(-h));
            let fd = [(ap[0] - am[0]) / (2.0 * h), (ap[1] - am[1]) / (2.0 * h)];
            let ad = [a[0].eps, a[1].eps];
            let scale = fd[0].abs().max(fd[1].abs());
            let err = (ad[0] - fd[0]).abs().max((ad[1] - fd[1]).abs());
            // truncation: (h/p)^2 = 1e-12 times the relative third derivative, which in
            // the band's delta reaches ~2.5e5 (the pieces' 1/delta^3 against a small total
            // derivative: measured 2.5e-5 at h = 1e-5), so 1e-6 relative allowed; plus the
            // rounding of the difference, 2 x (32 eps |a|) / (2h) for an acceleration of ~30
            // flops
            let a_mag = a[0].re.abs().max(a[1].re.abs());
            let tol = 1e-6 * scale + 32.0 * EPS * a_mag / h;
            worst = worst.max(err / tol);
            assert!(
                err < tol && scale > 0.0 || err == 0.0 && scale == 0.0,
                "{} param {k}: AD {ad:?} vs FD {fd:?}",
                env.kind()
            );
        }
    }
    eprintln!("AD vs central FD in the parameters: worst error / tolerance {worst:.2e}");
}

/// Truth level: a subsonic Ostriker injection at M in [0.1, 0.133] (c_s = 10; |v| runs from
/// 1 to 1.33) dephases like the power law with the limit's (kappa, p) = (A/(3 c_s^3), alpha),
/// larger by the force's relative excess 3/5 M^2 + 3/7 M^4, which lies in [6.0e-3, 1.08e-2]
/// over the span: the dephasing ratio minus 1 must lie in that bracket (the dephasings, ~0.9
/// rad, are linear in the force to ~1e-4 relative, and the truth's rtol-1e-13 error, ~1e-7
/// rad, is 1e-7 of them).
#[test]
fn truth_dephasing_of_subsonic_friction_matches_the_limit_power_law() {
    let sys = System::paper();
    let t_end = sys.t_end(0.9);
    let phase = |law: &ForceLaw<f64>| {
        Truth::solve(&sys, law, t_end, 1e-13)
            .unwrap()
            .phase_at(t_end)
            .unwrap()
    };
    let o = ostriker(9e-6, 1.0, 10.0, 3.0);
    let (kappa, p) = o.subsonic_limit();
    let vac = phase(&sys.vacuum());
    let d_os = phase(&sys.vacuum().with_env(Environment::Ostriker(o))) - vac;
    let d_pl = phase(&sys.vacuum().with_drag(kappa, p)) - vac;
    let excess = d_os / d_pl - 1.0;
    let (m0, m1): (f64, f64) = (0.1, 0.1334);
    let (lo, hi) = (0.6 * m0 * m0, 0.6 * m1 * m1 + 3.0 / 7.0 * m1.powi(4));
    eprintln!(
        "truth: Ostriker dephasing {d_os:.6} rad, power law {d_pl:.6} rad, excess {excess:.4e} (bracket [{lo:.3e}, {hi:.3e}])"
    );
    assert!(excess > lo && excess < hi, "{excess}");
}

/// The spec's `[data] force` and the CLI's `--force` give the same environment (so the same
/// truth); bad values name the field.
#[test]
fn spec_and_cli_force_agree_and_bad_values_name_the_field() {
    let spec = |force: &str| {
        format!("name = \"t\"\n[data]\nsource = \"truth\"\nkappa = 3e-8\nforce = {force}\n")
    };
    let plan = |force: &str| FitSpec::parse(&spec(force), "t.toml").and_then(|s| s.plan("t.toml"));
    let pairs = [
        (
            "{ kind = \"ostriker\", A = 1e-6, alpha = 1.5, c_s = 0.4, ln_lambda = 3 }",
            "kind=ostriker,A=1e-6,alpha=1.5,c_s=0.4,ln_lambda=3",
        ),
        ("{ kind = \"eddington\", rate = 1e-9 }", "kind=eddington,rate=1e-9"),
        ("{ kind = \"bondi\", B = 1e-9, alpha = 1 }", "kind=bondi,B=1e-9,alpha=1"),
        (
            "{ kind = \"torque\", C = -1e-8, beta = 0.5, gamma = 0.5 }",
            "kind=torque,C=-1e-8,beta=0.5,gamma=0.5",
        ),
        (
            "{ kind = \"edge\", r_edge = 0.7, w = 0.05, inner = { kind = \"drag\", kappa = 3e-8, p = 1 } }",
            "kind=edge,r_edge=0.7,w=0.05,inner=drag,kappa=3e-8,p=1",
        ),
        (
            "{ kind = \"edge\", r_edge = 0.7, w = 0.05, inner = { kind = \"ostriker\", A = 1e-6, alpha = 1.5, c_s = 0.4, ln_lambda = 3, delta = 0.1 } }",
            "kind=edge,r_edge=0.7,w=0.05,inner=ostriker,A=1e-6,alpha=1.5,c_s=0.4,ln_lambda=3,delta=0.1",
        ),
    ];
    for (toml, cli) in pairs {
        let p = plan(toml).unwrap();
        let DataPlan::Truth(inj) = p.data else {
            panic!("truth")
        };
        assert_eq!(inj.kappa, 3e-8);
        assert_eq!(inj.force, Some(parse_force(cli).unwrap()), "{cli}");
    }
    for (toml, needles) in [
        (
            "{ kind = \"ostriker\", A = 1e-6, alpha = 1.5, c_s = 0, ln_lambda = 3 }",
            &["data.force.c_s", "= 0"][..],
        ),
        (
            "{ kind = \"edge\", r_edge = 0.7, w = -1, inner = { kind = \"drag\", kappa = 3e-8, p = 1 } }",
            &["data.force.w", "-1"][..],
        ),
        (
            "{ kind = \"edge\", r_edge = 0.7, w = 1, inner = { kind = \"drag\", kappa = -3e-8, p = 1 } }",
            &["data.force.inner.kappa"][..],
        ),
        ("{ kind = \"wind\", A = 1 }", &["unknown variant", "wind"][..]),
        ("{ kind = \"eddington\", rate = 1, mdot = 2 }", &["unknown field", "mdot"][..]),
        ("{ kind = \"torque\", K = 1e-8, C = 1e-8 }", &["data.force.K/p/C/beta/gamma"][..]),
    ] {
        let e = plan(toml).unwrap_err().to_string();
        for n in needles {
            assert!(e.contains(n), "{toml}: {e}");
        }
    }
}
