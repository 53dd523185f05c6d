//! The metagrain design `(N_lobe, A)` and the grain shape it defines.

use std::f64::consts::PI;

use super::Point;
use crate::error::{Error, Result};

/// Default outer radius of a grain, `R = 5 mm` (PROTOCOL.md section 1).
pub const DEFAULT_RADIUS_M: f64 = 5.0e-3;

/// The void area as a fraction of `pi R^2`: the reference circular void of
/// radius `0.6 R` has `0.36 pi R^2`, and every design keeps it.
pub const VOID_AREA_FRACTION: f64 = 0.36;

/// The largest lobe number accepted. The designs of interest stop at 42; a
/// bound keeps a typo (`420`) from starting a mesh of millions of elements.
pub const MAX_LOBES: u32 = 256;

/// A void design: `N_lobe` lobes of amplitude `A` (in units of `R`).
///
/// `N_lobe = 0, A = 0` is the reference design (the "donut"); any other
/// combination with either one zero is invalid. A `Design` can only be built
/// through [`Design::new`], so every value of this type is valid.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "DesignFields")]
pub struct Design {
    lobes: u32,
    amplitude_r: f64,
}

/// A design as read from JSON, checked by [`Design::new`].
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct DesignFields {
    lobes: u32,
    amplitude_r: f64,
}

impl TryFrom<DesignFields> for Design {
    type Error = Error;
    fn try_from(f: DesignFields) -> Result<Self> {
        Design::new(f.lobes, f.amplitude_r)
    }
}

impl Design {
    /// The reference design ("donut"): a circular void of radius `0.6 R`.
    pub const DONUT: Design = Design {
        lobes: 0,
        amplitude_r: 0.0,
    };

    /// Validates and builds a design. `amplitude_r` is `A / R`.
    ///
    /// Rejected, with the parameter named: non-finite or negative `A`;
    /// `N_lobe = 0` with `A != 0` or `A = 0` with `N_lobe != 0`;
    /// `N_lobe > MAX_LOBES`; a void that touches or crosses the outer boundary
    /// (`r0 + A >= R`) or itself (`r0 - A <= 0`, i.e. `A >= sqrt(0.24)`).
    pub fn new(lobes: u32, amplitude_r: f64) -> Result<Self> {
        if !amplitude_r.is_finite() || amplitude_r < 0.0 {
            return Err(Error::invalid(
                "amplitude A",
                amplitude_r,
                "a finite number >= 0, in units of R",
            ));
        }
        if lobes > MAX_LOBES {
            return Err(Error::invalid(
                "lobes N_lobe",
                lobes,
                format!("an integer from 0 to {MAX_LOBES} (0 only with A = 0)"),
            ));
        }
        if (lobes == 0) != (amplitude_r == 0.0) {
            return Err(Error::invalid(
                "design (N_lobe, A)",
                format!("({lobes}, {amplitude_r})"),
                "N_lobe = 0 together with A = 0 (the reference donut), or N_lobe >= 1 together with A > 0",
            ));
        }
        let r0 = (VOID_AREA_FRACTION - 0.5 * amplitude_r * amplitude_r).max(0.0).sqrt();
        if r0 - amplitude_r <= 0.0 {
            return Err(Error::invalid(
                "amplitude A",
                amplitude_r,
                format!(
                    "A < {:.6} (for larger A, r0 - A <= 0 and the void crosses itself)",
                    Self::max_amplitude_r()
                ),
            ));
        }
        if r0 + amplitude_r >= 1.0 {
            return Err(Error::invalid(
                "amplitude A",
                amplitude_r,
                "A with r0 + A < R (the void must not touch the outer boundary)",
            ));
        }
        Ok(Design { lobes, amplitude_r })
    }

    /// The supremum of valid amplitudes, `sqrt(0.24)` in units of R: there
    /// `r0 = A` and the void reaches the grain centre.
    pub fn max_amplitude_r() -> f64 {
        (VOID_AREA_FRACTION / 1.5).sqrt()
    }

    /// The "peanut", `N_lobe = 2, A = 0.16`.
    pub fn peanut() -> Self {
        Design {
            lobes: 2,
            amplitude_r: 0.16,
        }
    }

    /// Number of lobes `N_lobe`.
    pub fn lobes(&self) -> u32 {
        self.lobes
    }

    /// Amplitude `A / R` (dimensionless).
    pub fn amplitude_r(&self) -> f64 {
        self.amplitude_r
    }

    /// Whether this is the reference design (donut).
    pub fn is_reference(&self) -> bool {
        self.lobes == 0
    }

    /// Mean void radius `r0 / R = sqrt(0.36 - A^2 / 2)`.
    pub fn r0_r(&self) -> f64 {
        (VOID_AREA_FRACTION - 0.5 * self.amplitude_r * self.amplitude_r).sqrt()
    }

    /// How many rotations within a turn map the design onto itself: `N_lobe`,
    /// 1 for the donut (taken as symmetric under the full turn only, though
    /// it is under any rotation: its angles sample the mesh's rotation).
    pub fn symmetry_order(&self) -> u32 {
        self.lobes.max(1)
    }

    /// The rotation (radians) that maps the design onto itself: `2 pi / N_lobe`,
    /// `2 pi` for the donut (see [`Design::symmetry_order`]).
    pub fn symmetry_period(&self) -> f64 {
        2.0 * PI / self.symmetry_order() as f64
    }

    /// `theta_deg` reduced modulo the design's symmetry period, into
    /// `[0, 360 / N_lobe)` degrees (`[0, 360)` for the donut). A grain at
    /// `theta` and one at `theta + 360 / N_lobe` have the same shape; placing
    /// both with the reference mesh rotated by the reduced angle makes them
    /// the same discrete model too, bit for bit, so a uniform campaign's
    /// angles that differ by a period are one simulation.
    ///
    /// The reduction is made on `N_lobe theta` modulo 360, then divided by
    /// `N_lobe`: exact for angles whose product with `N_lobe` is (whole
    /// degrees: 180 and 192 degrees of `N_lobe = 26` reduce to 0 and 12
    /// exactly, where the period `360 / 26` as a double would leave
    /// 13.846... and 11.99...). An angle already within one period is
    /// returned as it is, and the reduction is idempotent.
    pub fn reduced_angle_deg(&self, theta_deg: f64) -> f64 {
        let n = self.symmetry_order() as f64;
        let turns = theta_deg * n;
        if (0.0..360.0).contains(&turns) {
            return theta_deg;
        }
        let r = turns.rem_euclid(360.0) / n;
        // Rounding may put the quotient back on the period (the reduced
        // angle must reduce to itself): that is the angle 0.
        if (0.0..360.0).contains(&(r * n)) {
            r
        } else {
            0.0
        }
    }

    /// A short human label, `donut` or `N=2 A=0.16`.
    pub fn label(&self) -> String {
        if self.is_reference() {
            "donut".to_string()
        } else {
            format!("N={} A={}", self.lobes, self.amplitude_r)
        }
    }
}

/// A grain: a design at a physical size. The void boundary, in polar
/// coordinates about the grain centre and at orientation `theta`, is
/// `r(phi) = r0 + A cos(N_lobe (phi - theta))`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GrainShape {
    /// The void design.
    pub design: Design,
    /// Outer radius `R` in metres.
    pub radius_m: f64,
}

impl GrainShape {
    /// A grain of `design` with outer radius `radius_m` (metres, finite, > 0).
    pub fn new(design: Design, radius_m: f64) -> Result<Self> {
        if !radius_m.is_finite() || radius_m <= 0.0 {
            return Err(Error::invalid("radius R", radius_m, "a finite length > 0 in metres"));
        }
        Ok(GrainShape { design, radius_m })
    }

    /// A grain of `design` at the default radius `R = 5 mm`.
    pub fn with_default_radius(design: Design) -> Self {
        GrainShape {
            design,
            radius_m: DEFAULT_RADIUS_M,
        }
    }

    /// `r0` in metres.
    pub fn r0_m(&self) -> f64 {
        self.design.r0_r() * self.radius_m
    }

    /// `A` in metres.
    pub fn amplitude_m(&self) -> f64 {
        self.design.amplitude_r() * self.radius_m
    }

    /// Void radius `r(phi)` (metres) at polar angle `phi`, orientation `theta`.
    #[inline]
    pub fn void_radius(&self, phi: f64, theta: f64) -> f64 {
        self.r0_m() + self.amplitude_m() * (self.design.lobes() as f64 * (phi - theta)).cos()
    }

    /// `dr/dphi` (metres per radian).
    #[inline]
    pub fn void_radius_derivative(&self, phi: f64, theta: f64) -> f64 {
        let n = self.design.lobes() as f64;
        -self.amplitude_m() * n * (n * (phi - theta)).sin()
    }

    /// The void boundary point at polar angle `phi` (metres, grain-centred).
    #[inline]
    pub fn void_point(&self, phi: f64, theta: f64) -> Point {
        let r = self.void_radius(phi, theta);
        [r * phi.cos(), r * phi.sin()]
    }

    /// Tangent `dp/dphi` of the void boundary (metres per radian).
    #[inline]
    pub fn void_tangent(&self, phi: f64, theta: f64) -> Point {
        let r = self.void_radius(phi, theta);
        let dr = self.void_radius_derivative(phi, theta);
        let (s, c) = phi.sin_cos();
        [dr * c - r * s, dr * s + r * c]
    }

    /// Exact void area, `0.5 * integral r^2 dphi = pi (r0^2 + A^2 / 2)`,
    /// which the area-preserving `r0` makes `0.36 pi R^2` (m^2).
    pub fn void_area_exact(&self) -> f64 {
        let (r0, a) = (self.r0_m(), self.amplitude_m());
        PI * (r0 * r0 + 0.5 * a * a)
    }

    /// The target void area `0.36 pi R^2` (m^2).
    pub fn void_area_target(&self) -> f64 {
        VOID_AREA_FRACTION * PI * self.radius_m * self.radius_m
    }

    /// Solid area of the grain, `pi R^2 - void` (m^2), of the exact shape.
    pub fn solid_area_exact(&self) -> f64 {
        PI * self.radius_m * self.radius_m - self.void_area_exact()
    }
}
