//! Fixtures shared by the integration tests (`mod common;` in each test file).
#![allow(dead_code)]

use sinfonia::integrators::truth::one_window;
use sinfonia::physics::kepler::flow_f64;
use sinfonia::physics::system::{ForceLaw, State};

/// Largest componentwise difference of two states.
pub fn maxdiff(a: &State, b: &State) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The one-window reference: `(W_true, end)` with `end = Phi_true_h(z)` from one DOP853 solve
/// of the window at rtol 1e-14 and `W_true = PhiK_{-h}(end)` its interaction-picture
/// endpoint.
pub fn w_true(law: &ForceLaw<f64>, z: &State, h: f64) -> (State, State) {
    let end = one_window(law, z, h, 1e-14).unwrap();
    (flow_f64(&end, -h).unwrap(), end)
}

/// A fresh directory under the system temp dir, removed on drop.
pub struct Tmp(pub std::path::PathBuf);

static TMP_COUNTER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

impl Tmp {
    pub fn new(tag: &str) -> Tmp {
        let n = TMP_COUNTER.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let d = std::env::temp_dir().join(format!(
            "sinfonia-test-{tag}-{}-{n}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.subsec_nanos())
                .unwrap_or(0)
        ));
        std::fs::create_dir_all(&d).unwrap();
        Tmp(d)
    }
    pub fn p(&self, name: &str) -> std::path::PathBuf {
        self.0.join(name)
    }
    pub fn write(&self, name: &str, text: &str) -> std::path::PathBuf {
        let p = self.p(name);
        std::fs::write(&p, text).unwrap();
        p
    }
    pub fn read(&self, name: &str) -> String {
        std::fs::read_to_string(self.p(name)).unwrap()
    }
    /// Names in the directory (not recursive), sorted.
    pub fn names(&self) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(&self.0)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// One finished run of the built binary: its exit code (`None`: killed by a signal) and text.
pub struct Out {
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

/// Run `cmd` to completion; a panic in it fails the test (`what` names the command line).
pub fn run_bin(cmd: &mut std::process::Command, what: &str) -> Out {
    let o = cmd.output().expect("run sinfonia");
    let out = Out {
        code: o.status.code(),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    };
    assert!(
        !out.stderr.contains("panicked"),
        "`{what}` panicked:\n{}",
        out.stderr
    );
    out
}

/// The proptest configuration of the property and fuzz tests: `cases` cases from a fixed
/// seed, so that `cargo test` (and CI) draws the same inputs on every run and a red run is
/// a change in the code, never a new draw. Deeper or other searches are one variable away:
/// `PROPTEST_CASES=N` runs N cases per test, `PROPTEST_RNG_SEED=S` draws from seed S (a
/// failure found so is shrunk and saved in the test's `.proptest-regressions` file, which
/// every later run replays first).
pub fn prop_config(cases: u32) -> proptest::test_runner::Config {
    use proptest::test_runner::{Config, RngSeed};
    let env = Config::default(); // reads the PROPTEST_* variables
    let given = |k: &str| std::env::var_os(k).is_some();
    Config {
        cases: if given("PROPTEST_CASES") {
            env.cases
        } else {
            cases
        },
        rng_seed: if given("PROPTEST_RNG_SEED") {
            env.rng_seed
        } else {
            RngSeed::Fixed(0x5f1f_0a1a)
        },
        ..env
    }
}
