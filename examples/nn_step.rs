//! One training step of a 3x64 tanh MLP (batch 256, f64: forward, MSE, backward, Adam) with
//! the crate's own network, timed as in the candle comparison of issue 13: 50 warm-up
//! steps, then 5 timings of 500 steps, median microseconds per step. Run with
//! `RAYON_NUM_THREADS=1 cargo run --release --example nn_step` (and without it for two
//! threads).
//!
//! Measured on this 2-core machine (2026-12-17, busy: other builds running, load 2–4):
//! ours 1,640–1,980 us per step on one thread, 1,660 on two, one-sample forward 7.3–9.9 us;
//! candle-core 0.11.1 + candle-nn AdamW 3,102 us per step on one thread (quiet), 4,732 on two;
//! burn 0.22.1 did not finish building in 12 minutes.

use sinfonia::nn::{Adam, Mlp};
use std::time::Instant;

fn main() {
    let net0 = Mlp::glorot(&[3, 64, 64, 64, 4], 1, false).unwrap();
    let mut s: u64 = 42;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let xs: Vec<f64> = (0..256 * 3).map(|_| rnd()).collect();
    let ys: Vec<f64> = (0..256 * 4).map(|_| rnd()).collect();
    let mut net = net0.clone();
    let mut opt = Adam::new(net.params().len());
    let step = |net: &mut Mlp, opt: &mut Adam| {
        let (l, g) = net.loss_grad(&xs, |i, o, d| {
            let mut l = 0.0;
            for k in 0..4 {
                let e = o[k] - ys[4 * i + k];
                l += e * e;
                d[k] = 2.0 * e / 1024.0;
            }
            l / 1024.0
        });
        opt.step(net.params_mut(), &g, 1e-3);
        l
    };
    for _ in 0..50 {
        step(&mut net, &mut opt);
    }
    let mut times = Vec::new();
    let mut last = 0.0;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..500 {
            last = step(&mut net, &mut opt);
        }
        times.push(t.elapsed().as_secs_f64() * 1e6 / 500.0);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "3x64 tanh MLP, batch 256, f64: {:.0} us per training step (median of 5 x 500; min {:.0}, max {:.0}); threads {}; loss {last:.3e}",
        times[2],
        times[0],
        times[4],
        rayon::current_num_threads()
    );
    // one-sample forward pass, the cost inside a map
    let x = [0.1, -0.2, 0.3];
    let mut o = [0.0; 4];
    let t = Instant::now();
    for i in 0..200_000 {
        let xi = [x[0] + 1e-9 * i as f64, x[1], x[2]];
        net.forward(&xi, &mut o);
        std::hint::black_box(&o);
    }
    println!(
        "one-sample forward: {:.2} us",
        t.elapsed().as_secs_f64() * 1e6 / 200_000.0
    );
}
