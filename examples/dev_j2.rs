use sinfonia::maps::j2::*;
use sinfonia::maps::WindowMap;
use sinfonia::system::*;
fn rk4_ref(law: &ForceLaw<f64>, z: &State, h: f64, n: usize) -> State {
    let mut u = *z;
    let dt = h / n as f64;
    for _ in 0..n {
        let k1 = law.rhs(&u);
        let a = |x: &State, k: &State, s: f64| {
            [
                x[0] + s * k[0],
                x[1] + s * k[1],
                x[2] + s * k[2],
                x[3] + s * k[3],
            ]
        };
        let k2 = law.rhs(&a(&u, &k1, dt / 2.0));
        let k3 = law.rhs(&a(&u, &k2, dt / 2.0));
        let k4 = law.rhs(&a(&u, &k3, dt));
        for i in 0..4 {
            u[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    u
}
fn main() {
    let sys = System::paper();
    let law = sys.vacuum();
    let z = sys.z0();
    for (hname, h, nref) in [
        ("isco", sys.t_isco, 2000usize),
        ("orbit", t_orb(&z).unwrap(), 40000),
    ] {
        let r1 = rk4_ref(&law, &z, h, nref);
        let r2 = rk4_ref(&law, &z, h, nref * 2);
        let refd = (0..4).map(|i| (r1[i] - r2[i]).abs()).fold(0.0, f64::max);
        println!("{hname}: ref self-diff {refd:.2e}");
        for id in [
            "j2-single",
            "j2-exp1",
            "j2-exp",
            "j2-omega2-1",
            "j2-omega2",
            "j2-single+proj",
            "j2-exp1+proj",
            "j2-v0+proj",
        ] {
            let m = J2::from_id(id, law).unwrap();
            let t0 = std::time::Instant::now();
            let w = m.step(&z, h).unwrap();
            let dt = t0.elapsed().as_secs_f64();
            let err = (0..4).map(|i| (w[i] - r2[i]).abs()).fold(0.0, f64::max);
            let de = energy(&w) - energy(&r2);
            println!("  {id:16} err {err:.3e}  dE {de:.3e}  {:.1} us", dt * 1e6);
        }
        // Omega2 with the opposite sign
        let mut m = J2::from_id("j2-omega2", law).unwrap();
        let v1 = {
            let mut a = m.clone();
            a.generator = Generator::Omega1;
            a.generator_at(&z, h).unwrap()
        };
        let v12 = m.generator_at(&z, h).unwrap();
        let vm = [
            2.0 * v1[0] - v12[0],
            2.0 * v1[1] - v12[1],
            2.0 * v1[2] - v12[2],
            2.0 * v1[3] - v12[3],
        ];
        let _ = &mut m;
        println!(
            "  |Omega2| = {:.3e}",
            (0..4).map(|i| (v12[i] - v1[i]).abs()).fold(0.0, f64::max)
        );
        // endpoint with -Omega2 via a single-step exp to compare signs roughly
        let ep = |v: [f64; 4]| {
            let u = [z[0] + v[0], z[1] + v[1], z[2] + v[2], z[3] + v[3]];
            sinfonia::kepler::flow_f64(&u, h).unwrap()
        };
        for (nm, v) in [("+", v12), ("-", vm), ("0", v1)] {
            let w = ep(v);
            println!(
                "  single-step sign {nm}: err {:.3e}",
                (0..4).map(|i| (w[i] - r2[i]).abs()).fold(0.0, f64::max)
            );
        }
    }
}
