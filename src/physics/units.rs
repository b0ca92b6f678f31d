//! Physical units (SPEC 6): the toy's code units against seconds and solar masses.
//!
//! G = c = 1; lengths in r0, times in `T_u = (r0/M)^{3/2} M [s]`, `M [s] = M T_sun`. The
//! circular start has orbital angular frequency `1 / T_u`; the (2,2) gravitational-wave
//! harmonic has twice the orbital frequency and twice the orbital phase. The vacuum
//! dynamics in code units depends on `eps = nu (M/r0)^{5/2}` alone; with the initial
//! orbital angular frequency `omega0 = 1/T_u`, `eps = (M_c omega0)^{5/3}` where
//! `M_c = nu^{3/5} M` is the chirp mass, so a fitted (eps, T_u) is a fitted chirp mass and
//! initial frequency.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// `G Msun / c^3` in seconds.
pub const T_SUN_S: f64 = 4.925490947e-6;

/// Which phase a history holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum PhaseKind {
    /// The orbital phase `atan2(y, x)` (code units' own).
    #[default]
    Orbital,
    /// The (2,2) gravitational-wave phase: twice the orbital phase.
    Gw,
}

impl PhaseKind {
    /// Radians of this phase per radian of orbital phase.
    pub fn per_orbital(self) -> f64 {
        match self {
            PhaseKind::Orbital => 1.0,
            PhaseKind::Gw => 2.0,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            PhaseKind::Orbital => "orbital",
            PhaseKind::Gw => "gw",
        }
    }
}

/// A binary in physical units: total mass (solar masses), symmetric mass ratio, initial
/// separation (in units of M).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Physical {
    pub mass_msun: f64,
    pub nu: f64,
    pub r0: f64,
}

impl Physical {
    pub fn new(mass_msun: f64, nu: f64, r0: f64) -> Result<Self> {
        if !(mass_msun.is_finite() && mass_msun > 0.0) {
            return Err(Error::domain(
                "system.mass",
                mass_msun,
                "the total mass (solar masses) must be finite and > 0",
            ));
        }
        Ok(Physical { mass_msun, nu, r0 })
    }

    /// From the initial GW frequency (Hz) of the circular start: `omega0 = pi f_gw0`,
    /// `r0 / M = (M[s] omega0)^{-2/3}`.
    pub fn from_f_gw0(mass_msun: f64, nu: f64, f_gw0_hz: f64) -> Result<Self> {
        if !(f_gw0_hz.is_finite() && f_gw0_hz > 0.0) {
            return Err(Error::domain(
                "system.f_gw0",
                f_gw0_hz,
                "the initial GW frequency (Hz) must be finite and > 0",
            ));
        }
        let p = Self::new(mass_msun, nu, 1.0)?;
        let r0 = (p.m_s() * PI * f_gw0_hz).powf(-2.0 / 3.0);
        Ok(Physical { r0, ..p })
    }

    /// The total mass in seconds, `M T_sun`.
    pub fn m_s(&self) -> f64 {
        self.mass_msun * T_SUN_S
    }

    /// The code unit of time in seconds, `T_u = (r0/M)^{3/2} M [s]`.
    pub fn t_unit_s(&self) -> f64 {
        self.r0.powf(1.5) * self.m_s()
    }

    /// The GW frequency (Hz) of a circular orbit of radius `r` (code units, r0 = 1).
    pub fn f_gw_hz(&self, r: f64) -> f64 {
        r.powf(-1.5) / (PI * self.t_unit_s())
    }

    /// The initial GW frequency (Hz), `1 / (pi T_u)`.
    pub fn f_gw0_hz(&self) -> f64 {
        self.f_gw_hz(1.0)
    }

    /// The chirp mass `nu^{3/5} M` (solar masses).
    pub fn chirp_mass_msun(&self) -> f64 {
        self.nu.powf(0.6) * self.mass_msun
    }
}

/// The chirp mass (solar masses) of a coupling `eps` at a code time unit `T_u` (s):
/// `M_c = eps^{3/5} T_u / T_sun`.
pub fn chirp_mass_msun(eps: f64, t_unit_s: f64) -> f64 {
    eps.powf(0.6) * t_unit_s / T_SUN_S
}

/// The initial GW frequency (Hz) of a code time unit `T_u` (s): `1 / (pi T_u)`.
pub fn f_gw0_hz(t_unit_s: f64) -> f64 {
    1.0 / (PI * t_unit_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SPEC 6's binary neutron star: M = 2.8 Msun, nu = 1/4, r0 = 100 M gives
    /// T_u = 1.37914e-2 s and f_GW from 23.08 Hz to 54.7 Hz at r = 0.56234 r0.
    #[test]
    fn the_paper_system_as_a_binary_neutron_star() {
        let b = Physical::new(2.8, 0.25, 100.0).unwrap();
        assert!((b.t_unit_s() - 1.37914e-2).abs() < 1e-7, "{}", b.t_unit_s());
        assert!((b.f_gw0_hz() - 23.08).abs() < 5e-3, "{}", b.f_gw0_hz());
        assert!((b.f_gw_hz(0.56234) - 54.7).abs() < 0.05);
        // the two routes to the chirp mass agree: nu^{3/5} M and eps^{3/5} T_u / T_sun
        let eps = 0.25 * 100f64.powf(-2.5);
        let a = chirp_mass_msun(eps, b.t_unit_s());
        assert!((a - b.chirp_mass_msun()).abs() < 1e-12 * a, "{a}");
        // and the frequency route back to r0
        let c = Physical::from_f_gw0(2.8, 0.25, b.f_gw0_hz()).unwrap();
        assert!((c.r0 - 100.0).abs() < 1e-9);
    }
}
