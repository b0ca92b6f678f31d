//! Tests written against single-line mutations that once survived the suite or were caught
//! only by accident (issue 10, item 20): each asserts the figure it is about.
//! Run with `cargo test --release --test mutations -- --nocapture` to see the measured numbers.

use sinfonia::inference::data::history::PhaseHistory;
use sinfonia::inference::model::forward::shift;
use sinfonia::inference::model::rates::{PowerLaw, Rate, RateModel};
use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::j2::J2;
use sinfonia::physics::kepler::stumpff;
use sinfonia::physics::system::{ang_mom, energy, semi_major, ForceLaw, State, System};

const EPS: f64 = f64::EPSILON;

/// A bound state of semi-major axis `a` and eccentricity `e` at true anomaly `f` (mu = 1).
fn state(a: f64, e: f64, f: f64) -> State {
    let p = a * (1.0 - e * e);
    let r = p / (1.0 + e * f.cos());
    let vr = e * f.sin() / p.sqrt();
    let vt = (1.0 + e * f.cos()) / p.sqrt();
    let (s, c) = f.sin_cos();
    [r * c, r * s, vr * c - vt * s, vr * s + vt * c]
}

/// The chain's last endpoint lies at or before t_end and one more window would pass it
/// (chain.rs `run_hooked`, the end test `t + h > t_end (1 + 1e-14)`).
#[test]
fn chain_ends_at_or_before_t_end_and_one_more_window_passes_it() {
    let sys = System::paper();
    let map = J2::from_id("j2-exp", sys.vacuum()).unwrap();
    let z0 = sys.z0();
    // (rule, t_end): fixed windows that do not divide the span, fixed windows that divide it
    // exactly (the last endpoint is t_end itself), and Kepler-period windows.
    let cases = [
        (WindowRule::Fixed(3.0), 10.0),
        (WindowRule::Fixed(2.5), 10.0),
        (WindowRule::Orbits(1.0), 50.0),
        (WindowRule::Orbits(0.5), 20.0),
    ];
    for (rule, t_end) in cases {
        let ch = chain::run(&map, &rule, &sys, &z0, t_end, |_, w, _| Ok(*w)).unwrap();
        let (t, z) = ch.values();
        let last = *t.last().unwrap();
        let h = rule.h(z.last().unwrap()).unwrap();
        // Tolerance: the end test's own relative slack 1e-14 (a window that lands on t_end
        // to rounding counts as inside).
        assert!(
            last <= t_end * (1.0 + 1e-14),
            "{rule:?}: last endpoint {last} is past t_end = {t_end}"
        );
        assert!(
            last + h > t_end * (1.0 + 1e-14),
            "{rule:?}: one more window ({last} + {h}) would still end before t_end = {t_end}"
        );
        assert!(ch.windows() >= 2, "{rule:?}: only {} windows", ch.windows());
    }
}

/// Stumpff c2, c3 against their closed forms on both sides of the series switch (|z| = 0.5).
#[test]
fn stumpff_matches_closed_forms_on_both_sides_of_the_switch() {
    // Closed forms. c2 by the half-angle identity 1 - cos s = 2 sin^2(s/2) (no cancellation:
    // good to a few eps); c3 = (s - sin s)/(z s) as written (s - sin s cancels: its rounding
    // is about eps s / (s - sin s) relative, which is below 14 eps for |z| >= 0.49 and
    // grows as 6/|z| for small |z|).
    let closed = |z: f64| -> (f64, f64) {
        if z > 0.0 {
            let s = z.sqrt();
            (2.0 * (0.5 * s).sin().powi(2) / z, (s - s.sin()) / (z * s))
        } else {
            let s = (-z).sqrt();
            (
                2.0 * (0.5 * s).sinh().powi(2) / (-z),
                (s.sinh() - s) / ((-z) * s),
            )
        }
    };
    // The reference's own rounding bound in c3, in units of eps (see above), plus 4 eps for
    // the function under test.
    let c3_ref_ulps = |z: f64| {
        let s = z.abs().sqrt();
        let d = if z > 0.0 { s - s.sin() } else { s.sinh() - s };
        4.0 + 2.0 * s / d
    };
    let mut worst2: f64 = 0.0;
    let mut worst3: f64 = 0.0;
    for &m in &[
        1e-4, 1e-2, 0.1, 0.2, 0.3, 0.4, 0.45, 0.49, 0.499, 0.4999999, 0.5, 0.5000001, 0.51, 0.6,
        1.0, 2.0,
    ] {
        for z in [m, -m] {
            let (c2, c3) = stumpff(z);
            let (r2, r3) = closed(z);
            let e2 = ((c2 - r2) / r2).abs() / EPS;
            let e3 = ((c3 - r3) / r3).abs() / EPS;
            println!("z = {z:+.7}: c2 err {e2:.1} eps, c3 err {e3:.1} eps");
            worst2 = worst2.max(e2);
            worst3 = worst3.max(e3 / c3_ref_ulps(z));
            // Tolerance: 8 eps for c2 (measured at most 2 eps; a series cut off at 1e-10
            // is off by ~1500 eps at |z| = 0.49); c3 within the reference's rounding bound.
            assert!(e2 <= 8.0, "c2({z}) = {c2} vs closed form {r2}: {e2:.1} eps");
            assert!(
                e3 <= c3_ref_ulps(z),
                "c3({z}) = {c3} vs closed form {r3}: {e3:.1} eps > {:.1}",
                c3_ref_ulps(z)
            );
        }
    }
    println!("worst c2 {worst2:.1} eps; worst c3 {worst3:.2} of its bound");
}

/// After the secular shift the changes in energy and angular momentum lie on the flux lock
/// dL = dE / omega, omega = a^(-3/2) the circular frequency at the start state's a, and
/// dE = Edot(a) h.
#[test]
fn shift_moves_along_the_flux_lock() {
    let rate = Rate::PowerLaw;
    let th = PowerLaw::theta(3e-6, 1.0);
    for &(a, e) in &[(1.0, 0.0), (0.5, 0.0), (0.5, 0.1), (0.3, 0.05)] {
        let z = state(a, e, 0.7);
        let h = 2.0 * std::f64::consts::PI * a.powf(1.5);
        // The shift acts on the window's end state w (here a Kepler flow of z by h).
        let w = sinfonia::physics::kepler::flow_f64(&z, h).unwrap();
        let (s, a_used) = shift(&rate, &th, &z, &w, h, false, 0.0).unwrap();
        let a0 = semi_major(&z);
        assert!((a_used - a0).abs() <= 4.0 * EPS * a0, "a {a_used} vs {a0}");
        let de = energy(&s) - energy(&w);
        let dl = ang_mom(&s) - ang_mom(&w);
        let omega = a0.powf(-1.5);
        let de_want = rate.edot(&th, a0) * h;
        // Tolerance: E and L are O(1) and rounded at eps each, so dE and dL carry ~1e-16
        // absolute error against |dE| ~ 1e-5: 1e-9 relative is 100x above that rounding and
        // far below the factor omega^2 (4 at a = 0.5) a dE*omega lock would give.
        println!(
            "a = {a}, e = {e}: dE {de:.6e} (want {de_want:.6e}), dL omega/dE - 1 = {:.2e}",
            dl * omega / de - 1.0
        );
        assert!(
            ((de - de_want) / de_want).abs() < 1e-9,
            "dE {de} vs {de_want}"
        );
        assert!(
            ((dl * omega / de) - 1.0).abs() < 1e-9,
            "a = {a}: dL/dE = {} but 1/omega = {}",
            dl / de,
            1.0 / omega
        );
    }
}

/// The power-law rate is the drag's own flux on a circular orbit: `Edot(a) = F.v` of
/// `-kappa r^-p v` at r = a, v = a^(-1/2), from the system's force law.
#[test]
fn power_law_rate_is_the_drag_flux_on_a_circular_orbit() {
    for &(kappa, p) in &[(3e-8, 1.0), (3e-6, 2.5), (1e-7, -0.5)] {
        let law = ForceLaw::none().with_drag(kappa, p);
        let th = PowerLaw::theta(kappa, p);
        for &a in &[1.0f64, 0.5, 0.2] {
            let z = [a, 0.0, 0.0, a.powf(-0.5)];
            let (flux, _) = law.fluxes(&z);
            let rate = Rate::PowerLaw.edot(&th, a);
            // Tolerance: both are one exp/pow and a few products: 16 eps relative.
            let rel = ((rate - flux) / flux).abs();
            assert!(
                rel < 16.0 * EPS,
                "kappa {kappa}, p {p}, a {a}: rate {rate} vs flux {flux} (rel {rel:.1e})"
            );
        }
    }
}

/// The phase history's Hermite interpolant and its rate against a smooth known phase between
/// the nodes, at the expected order: the value error falls ~16x per halving of the step
/// (cubic Hermite with O(h^4) node slopes), the rate's ~8x.
#[test]
fn hermite_history_converges_at_fourth_order() {
    let (w, c, d) = (0.3, 0.01, 0.5);
    let phi = |t: f64| w * t + c * t * t + d * t.sin();
    let dphi = |t: f64| w + 2.0 * c * t + d * t.cos();
    let errs: Vec<(f64, f64)> = [0.4f64, 0.2, 0.1, 0.05]
        .iter()
        .map(|&h| {
            let n = (20.0 / h).round() as usize;
            let t: Vec<f64> = (0..=n).map(|i| i as f64 * h).collect();
            let ph: Vec<f64> = t.iter().map(|&x| phi(x)).collect();
            let hist = PhaseHistory::new(&t, &ph, "test").unwrap();
            let (mut ev, mut er) = (0.0f64, 0.0f64);
            for &ti in &t[..n] {
                for s in [0.25, 0.5, 0.8] {
                    let x = ti + s * h;
                    let v = hist.phase_at(x).unwrap();
                    let (v2, r) = hist.phase_and_rate_at(x).unwrap();
                    assert_eq!(v, v2);
                    ev = ev.max((v - phi(x)).abs());
                    er = er.max((r - dphi(x)).abs());
                }
            }
            println!("h = {h}: value err {ev:.3e}, rate err {er:.3e}");
            (ev, er)
        })
        .collect();
    for k in 1..errs.len() {
        let (rv, rr) = (errs[k - 1].0 / errs[k].0, errs[k - 1].1 / errs[k].1);
        println!("halving {k}: value ratio {rv:.1}, rate ratio {rr:.1}");
        // Tolerance: the asymptotic ratios are 16 and 8; 11 and 5.5 leave room for the
        // pre-asymptotic first halving, while a basis one order short gives at most 8 and 4.
        assert!(
            rv > 11.0,
            "value error fell only {rv:.1}x on halving {k}: {errs:?}"
        );
        assert!(
            rr > 5.5,
            "rate error fell only {rr:.1}x on halving {k}: {errs:?}"
        );
    }
    // Absolute: at h = 0.05 the value error of the cubic Hermite on this phase is ~h^4 |phi''''|
    // / 384 ~ 1e-8; 1e-7 bounds it, the rate ~h^3 bound 1e-5.
    let (ev, er) = *errs.last().unwrap();
    assert!(ev < 1e-7, "value error {ev:.3e} at h = 0.05");
    assert!(er < 1e-5, "rate error {er:.3e} at h = 0.05");
}

/// RGB pixels of a PNG file: (width, height, bytes).
fn read_png(p: &std::path::Path) -> (usize, usize, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "expected an RGB PNG");
    buf.truncate(info.buffer_size());
    (info.width as usize, info.height as usize, buf)
}

/// Least-squares slope d(row)/d(column) of the pixels of colour `c` in columns `cols`, and
/// how many columns hold one.
fn slope_of(
    img: &(usize, usize, Vec<u8>),
    c: [u8; 3],
    cols: std::ops::Range<usize>,
) -> (f64, usize) {
    let (w, h, b) = img;
    let (mut pts, mut ncol) = (vec![], 0);
    for x in cols {
        let mut any = false;
        for y in 0..*h {
            let i = 3 * (y * w + x);
            if b[i..i + 3] == c {
                pts.push((x as f64, y as f64));
                any = true;
            }
        }
        ncol += any as usize;
    }
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    (sxy / sxx, ncol)
}

/// The line plot draws what it is given: a rising series in the first palette colour
/// (31, 119, 180) and a falling one in the second (214, 39, 40), each across the plot.
#[test]
fn line_plot_draws_each_series_where_it_belongs() {
    use sinfonia::cli::plot::{lines, Series};
    let d = std::env::temp_dir().join(format!("sinfonia-mut-plot-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join("lines.png");
    let x: Vec<f64> = (0..101).map(|i| i as f64 / 100.0).collect();
    let s = vec![
        Series {
            name: "rising".into(),
            x: x.clone(),
            y: x.clone(),
        },
        Series {
            name: "falling".into(),
            x: x.clone(),
            y: x.iter().map(|v| 1.0 - v).collect(),
        },
    ];
    lines(&p, &s, "t", "y", "test", false).unwrap();
    let img = read_png(&p);
    let (w, h) = (img.0, img.1);
    assert_eq!((w, h), (1000, 720));
    // The right half of the plot holds no legend (it sits upper left): only the lines.
    let cols = w / 2..w - 30;
    let (up, n_up) = slope_of(&img, [31, 119, 180], cols.clone());
    let (down, n_down) = slope_of(&img, [214, 39, 40], cols.clone());
    println!("rising: slope {up:.3} over {n_up} columns; falling: {down:.3} over {n_down}");
    // Tolerance: the plot area is about 860 x 580 px for the 1000 x 720 image (margins,
    // caption, label areas), so a unit diagonal has |slope| ~ 580/860 = 0.67 px per px;
    // measured 0.686; 0.5..0.9 allows for the exact layout. Columns: the lines span the
    // whole right half bar the right margin (~20 px), so at least 90% of the scanned columns
    // (measured 455 of 470).
    let want = (cols.len() as f64 * 0.9) as usize;
    assert!(
        n_up >= want && n_down >= want,
        "series drawn in {n_up} (rising, blue) and {n_down} (falling, red) of the right \
         half's columns, fewer than {want}"
    );
    assert!(
        (-0.9..-0.5).contains(&up),
        "rising series slope {up} (rows per column)"
    );
    assert!(
        (0.5..0.9).contains(&down),
        "falling series slope {down} (rows per column)"
    );
    let _ = std::fs::remove_dir_all(&d);
}
