//! The one multistart: a fit from every start in parallel, the results in start order, the
//! best by a key with ties to the first start. Deterministic whatever the thread count: the
//! runs are independent, collected in order, and the first failure in start order is the one
//! reported (rayon's `collect` into a `Result` would return whichever failed first in time).
//! The endpoint fits (`analysis::instrument`'s first optimiser and its line starts) and the
//! joint fits (`joint::fit_drag_all`) run through it.

use crate::error::Result;
use rayon::prelude::*;

/// `fit` from every start, in parallel; `(start, result)` in start order; the first error in
/// start order.
pub fn from_starts<S, R, F>(starts: &[S], fit: F) -> Result<Vec<(S, R)>>
where
    S: Copy + Send + Sync,
    R: Send,
    F: Fn(S) -> Result<R> + Sync,
{
    let runs: Vec<Result<R>> = starts.par_iter().map(|&s| fit(s)).collect();
    starts
        .iter()
        .zip(runs)
        .map(|(&s, r)| r.map(|r| (s, r)))
        .collect()
}

/// The index of the lowest `key` (ties to the first; `None` for no runs).
pub fn best<R>(runs: &[R], key: impl Fn(&R) -> f64) -> Option<usize> {
    (0..runs.len()).min_by(|&a, &b| key(&runs[a]).total_cmp(&key(&runs[b])))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    /// Results keep the start order on any thread count; the reported failure is the first
    /// failing start's, not the first to fail in time; ties go to the first start.
    #[test]
    fn results_keep_start_order_and_the_first_failure() {
        let starts: Vec<u64> = (0..64).collect();
        let slow_square = |s: u64| -> Result<u64> {
            // later starts finish first
            std::thread::sleep(std::time::Duration::from_micros(64 - s));
            Ok(s * s)
        };
        let r = from_starts(&starts, slow_square).unwrap();
        assert_eq!(r.iter().map(|x| x.0).collect::<Vec<_>>(), starts);
        assert!(r.iter().all(|(s, q)| *q == s * s));
        let fails = |s: u64| -> Result<u64> {
            std::thread::sleep(std::time::Duration::from_micros(200 - 3 * s));
            if s % 10 == 7 {
                Err(Error::msg(format!("start {s}")))
            } else {
                Ok(s)
            }
        };
        for _ in 0..5 {
            let e = from_starts(&starts, fails).unwrap_err();
            assert_eq!(e.to_string(), "start 7");
        }
        assert_eq!(best(&[3.0, 1.0, 2.0, 1.0], |x| *x), Some(1));
        assert_eq!(best(&[f64::NAN, 2.0], |x| *x), Some(1));
        assert_eq!(best::<f64>(&[], |x| *x), None);
    }
}
