use sinfonia::kepler::*;
use sinfonia::system::*;
fn main() {
    let sys = System::paper();
    let law = sys.vacuum();
    let z = sys.z0();
    for h in [sys.t_isco, 6.28] {
        let n = 200000;
        let t0 = std::time::Instant::now();
        let mut acc = 0.0;
        for i in 0..n {
            let w = flow_f64(&z, h * (1.0 + i as f64 * 1e-9)).unwrap();
            acc += w[0];
        }
        let dt = t0.elapsed().as_secs_f64() / n as f64;
        let t0 = std::time::Instant::now();
        for i in 0..n {
            let (_, v) = pullback(&z, h * (1.0 + i as f64 * 1e-9), |q| law.field(q)).unwrap();
            acc += v[2];
        }
        let dp = t0.elapsed().as_secs_f64() / n as f64;
        println!(
            "h={h:.4}: flow {:.0} ns, pullback {:.0} ns  ({acc:.3})",
            dt * 1e9,
            dp * 1e9
        );
    }
}
