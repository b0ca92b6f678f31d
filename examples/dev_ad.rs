use sinfonia::maps::j2::J2;
use sinfonia::maps::WindowMap;
use sinfonia::real::*;
use sinfonia::system::*;
fn main() {
    proj_check();
    vec_check();
    chain_check();
    let sys = System::paper();
    let z = sys.z0();
    let h = 6.2;
    for id in ["j2-v0", "j2-single", "j2-exp1"] {
        let m = J2::from_id(id, sys.vacuum()).unwrap();
        let md: J2<Dual64> = m.lift();
        let zd = [
            Dual64::new(z[0], 0.0),
            Dual64::new(z[1], 0.0),
            Dual64::new(z[2], 1.0),
            Dual64::new(z[3], 0.0),
        ];
        let out = md.step(&zd, Dual64::from(h)).unwrap();
        let e = 1e-7;
        let mut zp = z;
        zp[2] += e;
        let mut zm = z;
        zm[2] -= e;
        let wp = m.step(&zp, h).unwrap();
        let wm = m.step(&zm, h).unwrap();
        for i in 0..4 {
            println!(
                "{id} d w{i}/d vx: ad {:.6e} fd {:.6e}",
                out[i].eps,
                (wp[i] - wm[i]) / (2.0 * e)
            );
        }
    }
}
#[allow(dead_code)]
fn unused() {}
pub fn proj_check() {
    let w = [0.9, 0.3, -0.01, 1.02];
    let e0: f64 = energy(&w);
    let l0: f64 = ang_mom(&w);
    let wd: [Dual64; 4] = lift(&w);
    let out =
        sinfonia::projection::project(&wd, Dual64::new(e0 - 1e-6, 1.0), Dual64::from(l0)).unwrap();
    let d = 1e-9;
    let p = sinfonia::projection::project(&w, e0 - 1e-6 + d, l0).unwrap();
    let m = sinfonia::projection::project(&w, e0 - 1e-6 - d, l0).unwrap();
    for i in 0..4 {
        println!(
            "proj dE: ad {:.6e} fd {:.6e}",
            out[i].eps,
            (p[i] - m[i]) / (2.0 * d)
        );
    }
}
pub fn vec_check() {
    let sys = System::paper();
    let z = sys.z0();
    let m = J2::from_id("j2-exp1", sys.vacuum()).unwrap();
    let md: J2<DualSVec64<2>> = m.lift();
    let mut zd: [DualSVec64<2>; 4] = lift(&z);
    zd[2] = zd[2].derivative(0);
    let out = md.step(&zd, DualSVec64::<2>::from(6.2)).unwrap();
    for i in 0..4 {
        println!("vec: {:?}", out[i].eps);
    }
    let zd1: [Dual64; 4] = [
        Dual64::from(z[0]),
        Dual64::from(z[1]),
        Dual64::new(z[2], 1.0),
        Dual64::from(z[3]),
    ];
    let o1 = m.lift::<Dual64>().step(&zd1, Dual64::from(6.2)).unwrap();
    for i in 0..4 {
        println!("sca: {:?}", o1[i].eps);
    }
}
pub fn chain_check() {
    use sinfonia::chain::WindowRule;
    use sinfonia::forward::*;
    let sys = System::paper();
    let fwd = Forward {
        sys,
        arm: J2::from_id("j2-exp1", sys.vacuum()).unwrap(),
        rule: WindowRule::Orbits(1.0),
        entry: Entry::Shift { average_a: false },
        rate: sinfonia::rates::Rate::PowerLaw,
        t_end: 20.0,
    };
    let th = [(3e-6f64).ln(), 1.0];
    let td = [Dual64::new(th[0], 1.0), Dual64::from(th[1])];
    let cd = fwd.chain(Some(&td[..])).unwrap();
    let e = 1e-5;
    let cp = fwd.chain(Some(&[th[0] + e, th[1]][..])).unwrap();
    let cm = fwd.chain(Some(&[th[0] - e, th[1]][..])).unwrap();
    for n in 0..cd.t.len() {
        println!(
            "n={n} t ad {:.4e} fd {:.4e}",
            cd.t[n].eps,
            (cp.t[n] - cm.t[n]) / (2.0 * e)
        );
        for i in 0..4 {
            println!(
                "   z{i} ad {:.4e} fd {:.4e}",
                cd.z[n][i].eps,
                (cp.z[n][i] - cm.z[n][i]) / (2.0 * e)
            );
        }
    }
}
