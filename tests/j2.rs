//! SIMFONIA-J2, the network-free Magnusian maps (issue 3, deliverables 2, 3 and 5): chi1's
//! node convergence and its partial-window generators, the sign of Omega2 against W_true,
//! the exponentials (`exp1`, the converged `exp`) against an independent time-1 flow of V,
//! the single step's 1/K^2 error, the shell projection's targets and their arcs, and short
//! chained runs against a DOP853 truth.
//! Run with `cargo test --release --test j2 -- --nocapture` to see the measured numbers.

mod common;
use common::{maxdiff, w_true};
use sinfonia::bench::scoring::score;
use sinfonia::integrators::truth::{one_window, Truth};
use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::j2::J2;
use sinfonia::maps::WindowMap;
use sinfonia::physics::kepler::{flow_f64, pullback};
use sinfonia::physics::quadrature::gauss;
use sinfonia::physics::system::{ang_mom, energy, t_orb, ForceLaw, State, System};

fn setup() -> (System, ForceLaw<f64>, State) {
    let sys = System::paper();
    let law = sys.vacuum();
    let z = sys.z0();
    (sys, law, z)
}

fn arm(id: &str, law: ForceLaw<f64>) -> J2 {
    J2::from_id(id, law).unwrap()
}

fn maxabs(a: &State) -> f64 {
    a.iter().fold(0.0, |m, x| m.max(x.abs()))
}
fn axpy(a: &State, s: f64, b: &State) -> State {
    [
        a[0] + s * b[0],
        a[1] + s * b[1],
        a[2] + s * b[2],
        a[3] + s * b[3],
    ]
}

/// An independent time-1 flow of the field `v`: `k` classical RK4 steps of size 1/k.
fn rk4_flow(v: &dyn Fn(&State) -> State, z: &State, k: usize) -> State {
    let tau = 1.0 / k as f64;
    let mut u = *z;
    for _ in 0..k {
        let k1 = v(&u);
        let k2 = v(&axpy(&u, 0.5 * tau, &k1));
        let k3 = v(&axpy(&u, 0.5 * tau, &k2));
        let k4 = v(&axpy(&u, tau, &k3));
        for i in 0..4 {
            u[i] += tau / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
    }
    u
}

/// The generator field `w -> V(w)` of an arm for window h.
/// An arm with its node count pinned to its rule's count for a window h from z (the map
/// takes the rule at z for every stage; `generator_at` takes it at each state, and a state a
/// generator away can tip the count by one).
fn pinned(id: &str, law: ForceLaw<f64>, z: &State, h: f64) -> J2 {
    let mut m = arm(id, law);
    m.nodes.fixed = Some(m.node_count(z, h));
    m
}

fn field(m: &J2, h: f64) -> impl Fn(&State) -> State + '_ {
    move |w: &State| m.generator_at(w, h).unwrap()
}

#[test]
fn chi1_converges_with_node_count() {
    let (sys, law, z) = setup();
    let t = t_orb(&z).unwrap();
    let chi1 = |h: f64, n: usize| {
        arm(&format!("j2-exp:nodes={n}"), law)
            .generator_at(&z, h)
            .unwrap()
    };
    // T_isco: 4, 8, 16 nodes (measured 2.7e-23, 2.1e-22 on |chi1| = 1.5e-6)
    let (a4, a8, a16) = (
        chi1(sys.t_isco, 4),
        chi1(sys.t_isco, 8),
        chi1(sys.t_isco, 16),
    );
    let (d48, d816) = (maxdiff(&a4, &a8), maxdiff(&a8, &a16));
    eprintln!(
        "chi1 at T_isco: |chi1| = {:.3e}; |4 - 8 nodes| = {d48:.2e}, |8 - 16| = {d816:.2e}",
        maxabs(&a16)
    );
    assert!(d48 < 1e-16 && d816 < 1e-16);
    // one orbit: 8, 16, 32, 48 nodes
    let b: Vec<State> = [8, 16, 32, 48].iter().map(|&n| chi1(t, n)).collect();
    let d: Vec<f64> = (0..3).map(|i| maxdiff(&b[i], &b[i + 1])).collect();
    eprintln!(
        "chi1 at one orbit: |chi1| = {:.3e}; |8-16| = {:.2e}, |16-32| = {:.2e}, |32-48| = {:.2e}",
        maxabs(&b[3]),
        d[0],
        d[1],
        d[2]
    );
    // measured: 2.4e-13 (8 vs 16), 2.6e-18 (16 vs 32), 3.4e-19 (32 vs 48) on |chi1| = 9.5e-4
    assert!(d[1] < 1e-17, "16 vs 32 nodes at one orbit: {:e}", d[1]);
    assert!(d[0] > d[1], "not converging with the node count");
    // the default rules at one orbit: 8 nodes for the chi1-only maps (the full-window
    // weights), 16 where partial integrals enter (Omega2, the projection's own arc)
    let def = arm("j2-exp", law).generator_at(&z, t).unwrap();
    assert!(maxdiff(&def, &b[0]) < 1e-20);
    // (what the maps evaluate: the long-window part is applied per window, for chi1-only
    // maps)
    for (id, sixteen) in [
        ("j2-omega2", "j2-omega2:nodes=16"),
        ("j2-exp+proj", "j2-exp:nodes=16+proj"),
    ] {
        assert_eq!(arm(id, law).node_count(&z, t), 16, "{id}");
        let g = |id: &str| arm(id, law).generator_at(&z, t).unwrap();
        assert_eq!(g(id), g(sixteen), "{id}");
    }
    assert_eq!(arm("j2-exp", law).node_count(&z, t), 8);
    assert_eq!(def, b[0]);
    // an eccentric window (e = 0.3 here, above LONG_E_MAX) takes the 16-per-orbit rule
    let ze: State = [1.0, 0.0, 0.0, 1.14];
    let te = t_orb(&ze).unwrap();
    let g = |id: &str| arm(id, law).generator_at(&ze, te).unwrap();
    assert_eq!(g("j2-exp"), g("j2-exp:nodes=16"));
    assert_ne!(g("j2-exp"), g("j2-exp:nodes=8"));
}

/// The chained end phase of the shipped fit's model (j2-exp@orbit, drag in the generator,
/// 0.9 t_coal) against its nodes per orbit: the default 8 is within 1e-8 rad of 16 (measured
/// 2.8e-10; the truth's own error is 4.2e-8), 16 and 32 agree to rounding (measured 1.4e-13),
/// and 6 is measurably off (5.8e-8), so the comparison can fail.
#[test]
fn chained_phase_converges_with_nodes_per_orbit() {
    let sys = System::paper();
    let mut law = sys.vacuum();
    law.drag = Some(sinfonia::physics::system::Drag {
        kappa: 3e-8,
        p: 1.0,
    });
    let t_end = sys.t_end(0.9);
    let end = |id: &str| {
        let m = arm(id, law);
        let ch = chain::run(
            &m,
            &WindowRule::Orbits(1.0),
            &sys,
            &sys.z0(),
            t_end,
            |_, w, _| Ok(*w),
        )
        .unwrap();
        let z = ch.z[ch.windows()];
        (ch.windows(), z[1].atan2(z[0]))
    };
    let (n, def) = end("j2-exp");
    let (_, p6) = end("j2-exp:per-orbit=6");
    let (_, p16) = end("j2-exp:per-orbit=16");
    let (_, p32) = end("j2-exp:per-orbit=32");
    let d = |a: f64, b: f64| sinfonia::physics::system::wrap(a - b).abs();
    eprintln!(
        "j2-exp@orbit chained end phase ({n} windows): |8 - 16| = {:.2e}, |16 - 32| = {:.2e}, |6 - 16| = {:.2e} rad",
        d(def, p16),
        d(p16, p32),
        d(p6, p16)
    );
    assert!(d(def, p16) < 1e-8, "{:e}", d(def, p16));
    assert!(d(p16, p32) < 1e-11, "{:e}", d(p16, p32));
    assert!(d(p6, p16) > 1e-8, "{:e}", d(p6, p16));
}

#[test]
fn partial_window_generators_match_independent_quadrature() {
    // chi1(z, s_k) = h sum_j S_kj A_j (spectral integration matrix on the rule's nodes), against
    // an independent 48-point Gauss rule of the same integrand A(s)(z) on [0, s_k]. The
    // integration matrix is exact for degree < n (the full-window weights for degree < 2n), so
    // the partial integrals converge spectrally but more slowly than chi1 itself: measured
    // 7e-16 (T_isco, 8 nodes); one orbit 4.4e-9 / 3.5e-14 / 7e-15 (16 / 24 / 32 nodes); two
    // orbits 5e-13 / 3e-14 (32 / 48).
    let (sys, law, z) = setup();
    let t = t_orb(&z).unwrap();
    for (h, n, tol) in [
        (sys.t_isco, 8, 1e-14),
        (t, 16, 1e-8),
        (t, 24, 1e-12),
        (t, 32, 1e-13),
        (2.0 * t, 32, 1e-11),
        (2.0 * t, 48, 1e-12),
    ] {
        let rule = gauss(n);
        let a: Vec<State> = rule
            .nodes
            .iter()
            .map(|&x| pullback(&z, h * x, |q| law.field(q)).unwrap().1)
            .collect();
        let fine = gauss(48);
        let mut worst = 0.0f64;
        for k in 0..n {
            let sk = h * rule.nodes[k];
            let mut spec = [0.0; 4];
            for (j, aj) in a.iter().enumerate() {
                spec = axpy(&spec, h * rule.s(k, j), aj);
            }
            let mut indep = [0.0; 4];
            for (x, w) in fine.nodes.iter().zip(&fine.weights) {
                let v = pullback(&z, sk * x, |q| law.field(q)).unwrap().1;
                indep = axpy(&indep, sk * w, &v);
            }
            let rel = maxdiff(&spec, &indep) / maxabs(&indep);
            worst = worst.max(rel);
        }
        // the full window: the weights give chi1 itself
        let mut full = [0.0; 4];
        for (aj, w) in a.iter().zip(&rule.weights) {
            full = axpy(&full, h * w, aj);
        }
        let g = arm(&format!("j2-exp:nodes={n}"), law)
            .generator_at(&z, h)
            .unwrap();
        eprintln!(
            "partial generators, h = {h:.4}, {n} nodes: worst relative difference {worst:.2e}; chi1 {:.2e}",
            maxdiff(&full, &g) / maxabs(&g)
        );
        assert!(
            worst < tol,
            "h={h}: spectral partial integrals off by {worst:e}"
        );
        assert!(maxdiff(&full, &g) <= 1e-13 * maxabs(&g));
    }
}

/// Endpoint of the time-1 flow of `v` from z by `k` RK4 steps, then `PhiK_h`.
fn endpoint(v: &dyn Fn(&State) -> State, z: &State, h: f64, k: usize) -> (State, State) {
    let u = rk4_flow(v, z, k);
    (u, flow_f64(&u, h).unwrap())
}

/// An independent implicit-midpoint step of size 1 for the field `v`: `u = z + v((z+u)/2)` by
/// fixed-point iteration to rounding.
fn midpoint1(v: &dyn Fn(&State) -> State, z: &State) -> State {
    let mut u = axpy(z, 1.0, &v(z));
    for _ in 0..100 {
        let m = [
            0.5 * (z[0] + u[0]),
            0.5 * (z[1] + u[1]),
            0.5 * (z[2] + u[2]),
            0.5 * (z[3] + u[3]),
        ];
        let next = axpy(z, 1.0, &v(&m));
        let d = maxdiff(&next, &u);
        u = next;
        if d == 0.0 {
            break;
        }
    }
    u
}

fn norm2(a: &State, b: &State) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn omega2_sign_against_w_true() {
    // One window of one orbit from z0, for V = Omega1, Omega1 + Omega2 and the wrong sign
    // 2 Omega1 - (Omega1 + Omega2), against W_true (DOP853 at rtol 1e-14, mapped back by
    // PhiK_{-h}); exp(V) both converged (an independent RK4(64) flow of the field V) and as the
    // single implicit-midpoint step (the paper's exp1, independent fixed-point iteration).
    let (_, law, z) = setup();
    let h = t_orb(&z).unwrap();
    let (wt, _) = w_true(&law, &z, h);
    let m1 = arm("j2-exp", law);
    let m12 = arm("j2-omega2", law);
    let v1 = field(&m1, h);
    let v12 = field(&m12, h);
    let vminus = |w: &State| {
        let (a, b) = (v1(w), v12(w));
        [
            2.0 * a[0] - b[0],
            2.0 * a[1] - b[1],
            2.0 * a[2] - b[2],
            2.0 * a[3] - b[3],
        ]
    };
    let mut conv = Vec::new();
    let mut single = Vec::new();
    for (name, v) in [
        ("Omega1", &v1 as &dyn Fn(&State) -> State),
        ("Omega1 + Omega2", &v12),
        ("Omega1 - Omega2", &vminus),
    ] {
        let u = rk4_flow(v, &z, 64);
        let u1 = midpoint1(v, &z);
        eprintln!(
            "one orbit from z0, {name}: |exp(V) z0 - W_true| converged {:.3e} (2-norm {:.3e}), single midpoint step {:.3e} (2-norm {:.3e})",
            maxdiff(&u, &wt),
            norm2(&u, &wt),
            maxdiff(&u1, &wt),
            norm2(&u1, &wt)
        );
        conv.push(norm2(&u, &wt));
        single.push(norm2(&u1, &wt));
    }
    eprintln!("|Omega2(z0)| = {:.3e}", norm2(&v12(&z), &v1(&z)));
    // converged exponential: the + sign cuts the error ~1e4x, the - sign doubles it
    assert!(
        conv[1] < 1e-3 * conv[0],
        "+ sign: {:e} vs {:e}",
        conv[1],
        conv[0]
    );
    assert!(
        conv[2] > 1.8 * conv[0],
        "- sign: {:e} vs {:e}",
        conv[2],
        conv[0]
    );
    // single midpoint step: the + sign cuts it ~100x (the step's own error then limits)
    assert!(
        single[1] < 0.02 * single[0],
        "exp1 + sign: {:e} vs {:e}",
        single[1],
        single[0]
    );
    assert!(single[2] > 1.8 * single[0]);
    // the SPEC's figures (2-norm, the single step): 3.65e-7 -> 2.85e-9, wrong sign 7.3e-7
    for (got, spec) in single.iter().zip([3.65e-7, 2.85e-9, 7.3e-7]) {
        assert!((got / spec - 1.0).abs() < 0.01, "{got:e} vs SPEC {spec:e}");
    }
    // the crate's own exponentials give the same numbers
    let u_crate = flow_f64(&m12.step(&z, h).unwrap(), -h).unwrap();
    assert!((norm2(&u_crate, &wt) - conv[1]).abs() < 0.05 * conv[1]);
}

#[test]
fn exponentials_against_an_independent_time1_flow() {
    // Reference: the time-1 flow of V = chi1 by an independent RK4 with 64 steps (its own
    // error: the 64 vs 128 difference, printed as "ref self"), then PhiK_h. The crate's
    // converged `exp` (default Rk4PerOrbit(1.0)), `tol=1e-15`, `rk4=1/8`, the single midpoint
    // step `exp1` and K midpoint sub-steps are measured against it; energies E(w) - E(ref).
    let (sys, law, z) = setup();
    let t = t_orb(&z).unwrap();
    let mut exp1_energy = Vec::new();
    for (label, h) in [
        ("T_isco", sys.t_isco),
        ("1/2 orbit", 0.5 * t),
        ("1 orbit", t),
        ("2 orbits", 2.0 * t),
    ] {
        let m = pinned("j2-exp", law, &z, h);
        let v = field(&m, h);
        let (_, refw) = endpoint(&v, &z, h, 64);
        let (_, ref2) = endpoint(&v, &z, h, 128);
        let self_err = maxdiff(&refw, &ref2);
        let conv = m.step(&z, h).unwrap();
        let tolm = pinned("j2-exp:tol=1e-15", law, &z, h).step(&z, h).unwrap();
        let e1 = pinned("j2-exp1", law, &z, h).step(&z, h).unwrap();
        let de = |w: &State| energy(w) - energy(&refw);
        eprintln!(
            "{label}: ref self {self_err:.1e}; |w - ref|: exp {:.2e}, tol=1e-15 {:.2e}, exp1 {:.2e}; energy: exp {:.1e}, exp1 {:.2e}",
            maxdiff(&conv, &refw),
            maxdiff(&tolm, &refw),
            maxdiff(&e1, &refw),
            de(&conv),
            de(&e1),
        );
        // exp1 is exactly the paper's single implicit-midpoint step
        let mine = flow_f64(&midpoint1(&v, &z), h).unwrap();
        assert!(
            maxdiff(&mine, &e1) < 64.0 * f64::EPSILON,
            "exp1 vs midpoint: {:e}",
            maxdiff(&mine, &e1)
        );
        // the converged exponentials agree with the reference to its own accuracy
        let floor = 16.0 * f64::EPSILON + 4.0 * self_err;
        assert!(maxdiff(&tolm, &refw) < floor, "{label}: tol=1e-15");
        assert!(
            maxdiff(&conv, &refw) < floor.max(1e-12),
            "{label}: default exp"
        );
        // and conserve the reference's energy to ~rounding
        assert!(de(&conv).abs() < 1e-14 && de(&tolm).abs() < 1e-14);
        exp1_energy.push(de(&e1));
        // K midpoint sub-steps: the error falls as 1/K^2 (where it is above rounding)
        let errs: Vec<f64> = [1usize, 2, 4, 8]
            .iter()
            .map(|k| de(&arm(&format!("j2-exp:mid={k}"), law).step(&z, h).unwrap()))
            .collect();
        eprintln!(
            "   energy error with K midpoint sub-steps, K = 1, 2, 4, 8: {:.3e} {:.3e} {:.3e} {:.3e}",
            errs[0], errs[1], errs[2], errs[3]
        );
        if errs[3].abs() > 1e-14 {
            for k in 0..3 {
                let r = errs[k] / errs[k + 1];
                assert!((3.8..4.2).contains(&r), "{label}: K ratio {r}");
            }
        }
    }
    // SPEC: exp1's one-window energy error 3e-13, 1.6e-10, 5e-9 at 1/2, 1, 2 orbits (same
    // sign: energy lost); at T_isco it is below rounding
    assert!(exp1_energy[0].abs() < 1e-15);
    for (got, spec) in exp1_energy[1..].iter().zip([3e-13, 1.6e-10, 5e-9]) {
        assert!(
            *got < 0.0 && (got.abs() / spec - 1.0).abs() < 0.2,
            "exp1 energy {got:e} vs SPEC {spec:e}"
        );
    }
}

#[test]
fn rk4_one_substep_per_orbit_is_converged() {
    // Rk4(1) vs Rk4(8) at one orbit (the justification of the default Rk4PerOrbit(1.0)), in
    // the interaction picture (independent RK4 of the same field) and at the endpoint (crate).
    let (_, law, z) = setup();
    let h = t_orb(&z).unwrap();
    for id in ["j2-exp", "j2-omega2"] {
        let m = pinned(id, law, &z, h);
        let v = field(&m, h);
        let (u1, u8) = (rk4_flow(&v, &z, 1), rk4_flow(&v, &z, 8));
        let base = id.split(':').next().unwrap();
        let w1 = pinned(&format!("{base}:rk4=1"), law, &z, h)
            .step(&z, h)
            .unwrap();
        let w8 = pinned(&format!("{base}:rk4=8"), law, &z, h)
            .step(&z, h)
            .unwrap();
        let (du, dw) = (maxdiff(&u1, &u8), maxdiff(&w1, &w8));
        let de = (energy(&w1) - energy(&w8)).abs();
        eprintln!(
            "{id}, one orbit: |RK4(1) - RK4(8)| interaction picture {du:.2e}, endpoint {dw:.2e}, energy {de:.1e} (|V| = {:.2e})",
            maxabs(&v(&z))
        );
        assert!(du < 1.5e-14, "{id}: {du:e}");
        assert!(dw < 3e-14, "{id}: {dw:e}");
        assert!(de < 1e-15);
    }
}

/// The own-arc flux targets recomputed here: nodes of the arm's rule (16 per orbit, at least
/// 8), partial generators by the integration matrix, `q_k = PhiK_{s_k}(z + chi1(z, s_k))`.
fn own_targets(law: &ForceLaw<f64>, z: &State, h: f64, start: bool) -> (f64, f64) {
    let n = ((16.0 * h / t_orb(z).unwrap()).ceil() as usize).clamp(8, 256);
    let rule = gauss(n);
    let a: Vec<State> = rule
        .nodes
        .iter()
        .map(|&x| pullback(z, h * x, |q| law.field(q)).unwrap().1)
        .collect();
    let (mut de, mut dl) = (0.0, 0.0);
    for k in 0..n {
        let mut p = *z;
        if !start {
            for (j, aj) in a.iter().enumerate() {
                p = axpy(&p, h * rule.s(k, j), aj);
            }
        }
        let q = flow_f64(&p, h * rule.nodes[k]).unwrap();
        let (e, l) = law.fluxes(&q);
        de += rule.weights[k] * e;
        dl += rule.weights[k] * l;
    }
    (de * h, dl * h)
}

#[test]
fn projection_lands_on_its_targets() {
    // E(w) = E(z) + dE and L(w) = L(z) + dL with the targets recomputed independently (own and
    // start arcs), to a few ulp of E ~ 0.5.
    let (sys, law, z) = setup();
    let t = t_orb(&z).unwrap();
    for h in [sys.t_isco, 0.25 * t, t] {
        for (id, start) in [
            ("j2-exp1+proj", false),
            ("j2-single+proj", false),
            ("j2-exp+proj", false),
            ("j2-omega2+proj", false),
            ("j2-exp1:arc=start+proj", true),
        ] {
            let w = arm(id, law).step(&z, h).unwrap();
            let (de, dl) = own_targets(&law, &z, h, start);
            let ee = (energy(&w) - (energy(&z) + de)).abs();
            let el = (ang_mom(&w) - (ang_mom(&z) + dl)).abs();
            let tol = 4.0 * f64::EPSILON; // 8 ulp of E ~ -0.5 and L ~ 1
            assert!(
                ee < tol && el < tol,
                "{id} h={h}: E off {ee:e}, L off {el:e}"
            );
        }
    }
}

#[test]
fn target_arcs_ordered_in_accuracy() {
    // The flux targets (dE, dL) of j2-exp1+proj on the three arcs against the true change of
    // the window, E(Phi_true(z)) - E(z) (DOP853 at rtol 1e-14; its floor measured against
    // rtol 1e-13). Start arc (first order) worse than the midpoint arc worse than the own arc
    // worse than the Picard arc (the own arc after one Picard iteration: issue 16).
    let (sys, law, z) = setup();
    let t = t_orb(&z).unwrap();
    for (label, h) in [
        ("T_isco", sys.t_isco),
        ("1/4 orbit", 0.25 * t),
        ("1 orbit", t),
    ] {
        let end = one_window(&law, &z, h, 1e-14).unwrap();
        let end13 = one_window(&law, &z, h, 1e-13).unwrap();
        let (te, tl) = (energy(&end) - energy(&z), ang_mom(&end) - ang_mom(&z));
        let floor = (energy(&end) - energy(&end13))
            .abs()
            .max((ang_mom(&end) - ang_mom(&end13)).abs())
            .max(2.0 * f64::EPSILON);
        let errs: Vec<f64> = ["start", "mid", "own", "picard"]
            .iter()
            .map(|arc| {
                let w = arm(&format!("j2-exp1:arc={arc}+proj"), law)
                    .step(&z, h)
                    .unwrap();
                let (de, dl) = (energy(&w) - energy(&z), ang_mom(&w) - ang_mom(&z));
                (de - te).abs().max((dl - tl).abs())
            })
            .collect();
        eprintln!(
            "{label}: true dE {te:.6e}, dL {tl:.6e} (truth floor {floor:.1e}); target errors: start {:.2e}, midpoint {:.2e}, own {:.2e}, picard {:.2e}",
            errs[0], errs[1], errs[2], errs[3]
        );
        if h == sys.t_isco {
            // the midpoint and own arcs are both at the truth's floor; the start arc is not
            assert!(errs[1] <= 2.0 * floor && errs[2] <= 2.0 * floor && errs[3] <= 2.0 * floor);
            assert!(errs[0] > 1e3 * floor);
        } else {
            assert!(
                errs[0] > 10.0 * errs[1] && errs[1] > 1.5 * errs[2],
                "{label}: {errs:?}"
            );
            assert!(errs[2] > 10.0 * floor);
            // measured: own / picard = 86 at 1/4 orbit (picard at the truth's floor), 2600
            // at one orbit
            let gain = if h == t { 500.0 } else { 20.0 };
            assert!(errs[2] > gain * errs[3], "{label}: {errs:?}");
        }
    }
}

#[test]
fn one_window_against_the_truth() {
    // The one-window map error |map(z0) - Phi_true(z0)| and the interaction-picture endpoint
    // against W_true, at T_isco and one orbit: single bracket worst, exp1 ~ exp at T_isco,
    // Omega1 + Omega2 best.
    let (sys, law, z) = setup();
    let t = t_orb(&z).unwrap();
    for (label, h) in [("T_isco", sys.t_isco), ("1 orbit", t)] {
        let (wt, end) = w_true(&law, &z, h);
        let err = |id: &str| {
            let w = arm(id, law).step(&z, h).unwrap();
            (maxdiff(&w, &end), maxdiff(&flow_f64(&w, -h).unwrap(), &wt))
        };
        let ids = ["j2-single", "j2-exp1", "j2-exp", "j2-omega2-1", "j2-omega2"];
        let e: Vec<(f64, f64)> = ids.iter().map(|id| err(id)).collect();
        eprint!("{label}, one window from z0, |map - truth| (|PhiK_-h map - W_true|):");
        for (id, (a, b)) in ids.iter().zip(&e) {
            eprint!(" {id} {a:.2e} ({b:.2e})");
        }
        eprintln!();
        assert!(e[0].0 > 10.0 * e[2].0, "single bracket not worst");
        assert!(e[4].0 < 0.01 * e[2].0, "Omega2 does not help");
        if h == sys.t_isco {
            assert!(
                (e[1].0 - e[2].0).abs() < 0.01 * e[2].0,
                "exp1 and exp differ at T_isco"
            );
            assert!(e[4].1 < 1e-15, "omega2 vs W_true at T_isco {:e}", e[4].1);
        } else {
            assert!(
                e[3].0 > 10.0 * e[4].0,
                "exp1's own error does not show at one orbit"
            );
        }
    }
}

fn dphi(
    sys: &System,
    law: &ForceLaw<f64>,
    id: &str,
    rule: WindowRule,
    truth: &Truth,
    t_end: f64,
) -> f64 {
    let m = arm(id, *law);
    let ch = chain::run(&m, &rule, sys, &sys.z0(), t_end, |_, w, _| Ok(*w)).unwrap();
    let (tt, zz) = ch.values();
    let sc = score(sys, &tt, &zz, truth, t_end / sys.t_coal).unwrap();
    assert!(!sc.lost && sc.trk == 1.0, "{id}: track lost");
    sc.dphi_rad.abs()
}

#[test]
fn chained_runs_order_the_arms() {
    // Short chains scored against a DOP853 truth (rtol 1e-14; floor = |phase(1e-13) -
    // phase(1e-14)| at the end).
    let (sys, law, z) = setup();
    let t_end = 2000.0 * sys.t_isco * (1.0 + 1e-12);
    let truth = Truth::solve(&sys, &law, t_end, 1e-14).unwrap();
    let truth13 = Truth::solve(&sys, &law, t_end, 1e-13).unwrap();
    let tf = 2000.0 * sys.t_isco;
    let floor = (truth.phase_at(tf).unwrap() - truth13.phase_at(tf).unwrap()).abs();
    let ids = [
        "j2-v0+proj",
        "j2-single",
        "j2-exp1",
        "j2-exp",
        "j2-single+proj",
        "j2-exp1+proj",
        "j2-omega2",
    ];
    let d: Vec<f64> = ids
        .iter()
        .map(|id| dphi(&sys, &law, id, WindowRule::Fixed(sys.t_isco), &truth, t_end))
        .collect();
    eprint!("2000 windows of T_isco (truth floor {floor:.1e}), |dphi|:");
    for (id, x) in ids.iter().zip(&d) {
        eprint!(" {id} {x:.2e}");
    }
    eprintln!();
    // v0+proj > single > exp1 ~ exp; the projection improves each map (z+chi1 by five
    // orders, exp1 by ~4x); z+chi1+proj and omega2 reach the truth floor within 10x
    assert!(d[0] > 3.0 * d[1] && d[1] > 100.0 * d[2]);
    assert!((d[2] - d[3]).abs() < 0.01 * d[2], "exp1 vs exp at T_isco");
    assert!(d[1] > 1e4 * d[4] && d[2] > 3.0 * d[5]);
    assert!(d[4] < 10.0 * floor && d[6] < 10.0 * floor);

    let t_end = 50.0 * t_orb(&z).unwrap() * (1.0 + 1e-9);
    let truth = Truth::solve(&sys, &law, t_end, 1e-14).unwrap();
    let ids = ["j2-single", "j2-exp1", "j2-exp", "j2-omega2-1", "j2-omega2"];
    let d: Vec<f64> = ids
        .iter()
        .map(|id| dphi(&sys, &law, id, WindowRule::Orbits(1.0), &truth, t_end))
        .collect();
    eprint!("50 windows of one orbit, |dphi|:");
    for (id, x) in ids.iter().zip(&d) {
        eprint!(" {id} {x:.2e}");
    }
    eprintln!();
    // single >> exp1 > exp > omega2-1 > omega2
    assert!(d[0] > 100.0 * d[1] && d[1] > 1.1 * d[2] && d[2] > 3.0 * d[3] && d[3] > 10.0 * d[4]);
}
