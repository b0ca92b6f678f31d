//! Weight files of the learned arms: one network and its side values (e.g. the amplitude
//! prior's fitted coefficients, the training losses) under a key that spells out every input
//! of the training run (architecture, data draw, schedule, seed, code version).
//!
//! Format: an [`output::blob`](crate::output::blob) with magic `SINFNNW1`, whose values are
//! `[n_sizes, sizes.., n_extra, extra.., weights..]`. Written atomically; a file whose key is
//! not the key the arm expects, or that is truncated or corrupted, is refused with its name.

use crate::error::{Error, Result};
use crate::nn::{Mlp, SympNet};
use crate::output::{atomic_write, blob};
use std::path::Path;

pub const MAGIC: &[u8; 8] = b"SINFNNW1";
/// Magic of a symplectic network's file ([`SympWeights`]).
pub const MAGIC_SYMP: &[u8; 8] = b"SINFSYM1";

/// A trained network file that can be written atomically.
pub trait Save {
    fn save(&self, path: &Path) -> Result<()>;
}

impl Save for Weights {
    fn save(&self, path: &Path) -> Result<()> {
        Weights::save(self, path)
    }
}

impl Save for SympWeights {
    fn save(&self, path: &Path) -> Result<()> {
        atomic_write(path, &self.to_bytes())
    }
}

fn check_key(what: &str, got: &str, key: &str) -> Result<()> {
    if got != key {
        return Err(Error::msg(format!(
            "{what}: trained for another configuration:\n  file key: {got}\n  expected: {key}"
        )));
    }
    Ok(())
}

/// A symplectic network ([`SympNet`]) with its side values and key. Format: a blob with
/// magic `SINFSYM1` whose values are `[n, width, layers, n_extra, extra.., weights..]`.
#[derive(Clone, Debug, PartialEq)]
pub struct SympWeights {
    pub key: String,
    pub net: SympNet,
    pub extra: Vec<f64>,
}

impl SympWeights {
    pub fn to_bytes(&self) -> Vec<u8> {
        let (n, w, l) = self.net.shape();
        let mut v = vec![n as f64, w as f64, l as f64, self.extra.len() as f64];
        v.extend_from_slice(&self.extra);
        v.extend_from_slice(self.net.params());
        blob::bytes(MAGIC_SYMP, &self.key, &v)
    }

    /// Parse a file's bytes and check the key; `what` names it in errors.
    pub fn from_bytes_keyed(b: &[u8], what: &str, key: &str) -> Result<SympWeights> {
        let (k, v) = blob::parse(b, MAGIC_SYMP, what)?;
        let bad = |why: &str| Error::msg(format!("{what}: {why}"));
        if v.len() < 4 {
            return Err(bad("truncated header"));
        }
        let count = |x: f64| -> Result<usize> {
            if (0.0..=1e7).contains(&x) && x.fract() == 0.0 {
                Ok(x as usize)
            } else {
                Err(bad(&format!("bad count {x}")))
            }
        };
        let (n, w, l, ne) = (count(v[0])?, count(v[1])?, count(v[2])?, count(v[3])?);
        if v.len() < 4 + ne {
            return Err(bad("truncated side values"));
        }
        let net =
            SympNet::from_params(n, w, l, v[4 + ne..].to_vec()).map_err(|e| bad(&e.to_string()))?;
        check_key(what, &k, key)?;
        Ok(SympWeights {
            key: k,
            net,
            extra: v[4..4 + ne].to_vec(),
        })
    }
}

/// A network with its side values and the key it was trained under.
#[derive(Clone, Debug, PartialEq)]
pub struct Weights {
    pub key: String,
    pub net: Mlp,
    pub extra: Vec<f64>,
}

impl Weights {
    /// The file's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let s = self.net.sizes();
        let mut v = Vec::with_capacity(2 + s.len() + self.extra.len() + self.net.params().len());
        v.push(s.len() as f64);
        v.extend(s.iter().map(|&n| n as f64));
        v.push(self.extra.len() as f64);
        v.extend_from_slice(&self.extra);
        v.extend_from_slice(self.net.params());
        blob::bytes(MAGIC, &self.key, &v)
    }

    /// Parse a file's bytes; `what` names it in errors.
    pub fn from_bytes(b: &[u8], what: &str) -> Result<Weights> {
        let (key, v) = blob::parse(b, MAGIC, what)?;
        let bad = |why: &str| Error::msg(format!("{what}: {why}"));
        let count = |x: f64| -> Result<usize> {
            if x >= 0.0 && x <= 1e7 && x.fract() == 0.0 {
                Ok(x as usize)
            } else {
                Err(bad(&format!("bad count {x}")))
            }
        };
        let ns = count(*v.first().ok_or_else(|| bad("empty"))?)?;
        if v.len() < 2 + ns {
            return Err(bad("truncated header"));
        }
        let sizes = v[1..1 + ns]
            .iter()
            .map(|&x| count(x))
            .collect::<Result<Vec<_>>>()?;
        let ne = count(v[1 + ns])?;
        if v.len() < 2 + ns + ne {
            return Err(bad("truncated side values"));
        }
        let extra = v[2 + ns..2 + ns + ne].to_vec();
        let net =
            Mlp::from_params(&sizes, v[2 + ns + ne..].to_vec()).map_err(|e| bad(&e.to_string()))?;
        Ok(Weights { key, net, extra })
    }

    /// Parse and check the key.
    pub fn from_bytes_keyed(b: &[u8], what: &str, key: &str) -> Result<Weights> {
        let w = Self::from_bytes(b, what)?;
        check_key(what, &w.key, key)?;
        Ok(w)
    }

    /// Write atomically (a failure leaves any earlier file as it was).
    pub fn save(&self, path: &Path) -> Result<()> {
        atomic_write(path, &self.to_bytes())
    }

    /// Read from a file and check the key.
    pub fn load(path: &Path, key: &str) -> Result<Weights> {
        let what = path.display().to_string();
        let b = std::fs::read(path).map_err(|e| Error::msg(format!("cannot read {what}: {e}")))?;
        Self::from_bytes_keyed(&b, &what, key)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_refusals() {
        let net = Mlp::glorot(&[3, 5, 4], 11, false).unwrap();
        let w = Weights {
            key: "k1".into(),
            net,
            extra: vec![1.5, -2.0],
        };
        let b = w.to_bytes();
        assert_eq!(Weights::from_bytes_keyed(&b, "mem", "k1").unwrap(), w);
        let e = Weights::from_bytes_keyed(&b, "mem", "k2")
            .unwrap_err()
            .to_string();
        assert!(e.contains("another configuration"), "{e}");
        let mut c = b.clone();
        c[40] ^= 1;
        let e = Weights::from_bytes(&c, "mem").unwrap_err().to_string();
        assert!(e.contains("checksum"), "{e}");
        let e = Weights::from_bytes(&b[..b.len() - 9], "mem")
            .unwrap_err()
            .to_string();
        assert!(e.contains("mem"), "{e}");
    }

    #[test]
    fn symplectic_round_trip_and_refusals() {
        let w = SympWeights {
            key: "s1".into(),
            net: SympNet::random(4, 5, 3, 0.1, 2).unwrap(),
            extra: vec![2.5e-6],
        };
        let b = w.to_bytes();
        assert_eq!(SympWeights::from_bytes_keyed(&b, "mem", "s1").unwrap(), w);
        let e = SympWeights::from_bytes_keyed(&b, "mem", "s2")
            .unwrap_err()
            .to_string();
        assert!(e.contains("another configuration"), "{e}");
        // an MLP file is not a symplectic one
        let m = Weights {
            key: "s1".into(),
            net: Mlp::glorot(&[3, 5, 4], 11, false).unwrap(),
            extra: vec![],
        };
        assert!(SympWeights::from_bytes_keyed(&m.to_bytes(), "mem", "s1").is_err());
    }
}
