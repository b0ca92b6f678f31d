//! Helpers the training examples share (`#[path = "support/mod.rs"] mod support;` in each:
//! a folder under `examples/` is not an example of its own).

#![allow(dead_code)]

/// A comma-separated seed list (`1,2,3`), the shipped seeds without one.
pub fn seeds(arg: Option<&String>) -> Vec<u64> {
    arg.map(|s| {
        s.split(',')
            .map(|x| {
                x.trim()
                    .parse()
                    .expect("SEEDS: positive integers, e.g. 1,2,3")
            })
            .collect()
    })
    .unwrap_or_else(|| vec![1, 2, 3])
}

/// The median (the mean of the middle two for an even count).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The largest over the smallest.
pub fn band(v: &[f64]) -> f64 {
    v.iter().cloned().fold(0.0, f64::max) / v.iter().cloned().fold(f64::INFINITY, f64::min)
}
