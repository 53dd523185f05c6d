//! Linear-elastic isotropic material in 2D (plane strain or plane stress).

use crate::error::{Error, Result};

/// The 2D idealisation of the out-of-plane direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Plane {
    /// Plane strain (`eps_zz = 0`): a long prism; the protocol's default.
    Strain,
    /// Plane stress (`sigma_zz = 0`): a thin plate.
    Stress,
}

/// Material constants. Forces are per metre of out-of-plane depth, so the
/// element thickness is 1 m.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Material {
    /// Young's modulus `E` (Pa). Default 5 MPa.
    pub youngs_pa: f64,
    /// Poisson's ratio `nu`. Default 1/3.
    pub poisson: f64,
    /// Density `rho` (kg/m^3). Default 1180.
    pub density_kg_m3: f64,
    /// Plane strain (default) or plane stress.
    pub plane: Plane,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            youngs_pa: 5.0e6,
            poisson: 1.0 / 3.0,
            density_kg_m3: 1180.0,
            plane: Plane::Strain,
        }
    }
}

impl Material {
    /// Checks `E > 0`, `-1 < nu < 0.5`, `rho > 0`, all finite.
    pub fn validate(&self) -> Result<()> {
        if !self.youngs_pa.is_finite() || self.youngs_pa <= 0.0 {
            return Err(Error::invalid(
                "Young's modulus E",
                self.youngs_pa,
                "a finite modulus > 0 in Pa",
            ));
        }
        if !self.poisson.is_finite() || self.poisson <= -1.0 || self.poisson >= 0.5 {
            return Err(Error::invalid(
                "Poisson's ratio nu",
                self.poisson,
                "a number in (-1, 0.5)",
            ));
        }
        if !self.density_kg_m3.is_finite() || self.density_kg_m3 <= 0.0 {
            return Err(Error::invalid(
                "density rho",
                self.density_kg_m3,
                "a finite density > 0 in kg/m^3",
            ));
        }
        Ok(())
    }

    /// Shear modulus `mu = E / (2 (1 + nu))` (Pa).
    pub fn shear_modulus(&self) -> f64 {
        self.youngs_pa / (2.0 * (1.0 + self.poisson))
    }

    /// The in-plane Lame constant: `lambda = E nu / ((1 + nu)(1 - 2 nu))` in
    /// plane strain, `E nu / (1 - nu^2)` in plane stress (Pa).
    pub fn lambda(&self) -> f64 {
        let (e, nu) = (self.youngs_pa, self.poisson);
        match self.plane {
            Plane::Strain => e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)),
            Plane::Stress => e * nu / (1.0 - nu * nu),
        }
    }

    /// The elasticity matrix `D` in Voigt form, `sigma = D (eps_xx, eps_yy, gamma_xy)`.
    pub fn d_matrix(&self) -> [[f64; 3]; 3] {
        let (l, m) = (self.lambda(), self.shear_modulus());
        [[l + 2.0 * m, l, 0.0], [l, l + 2.0 * m, 0.0], [0.0, 0.0, m]]
    }

    /// Dilatational wave speed `sqrt((lambda + 2 mu) / rho)` (m/s).
    pub fn p_wave_speed(&self) -> f64 {
        ((self.lambda() + 2.0 * self.shear_modulus()) / self.density_kg_m3).sqrt()
    }
}
