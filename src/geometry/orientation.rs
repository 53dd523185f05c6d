//! Per-grain orientations `theta` (PROTOCOL.md section 6).
//!
//! Random orientations use a portable generator: ChaCha8 (rand_chacha)
//! keyed with the 32-byte seed whose first 8 bytes are the user's 64-bit seed
//! in little-endian order and whose other bytes are zero. Grain `i` (in the
//! lattice order of [`super::CellLayout::grain_centres`]) takes the `i`-th
//! 64-bit output `x` and gets `theta = period * (x >> 11) * 2^-53`, with
//! `period = 360 / N_lobe` degrees (`360` for the donut). The generator is
//! defined bit for bit, so a seed gives the same orientations on every machine.

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

use super::Design;

/// How the grains of a cell are oriented.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrientationProtocol {
    /// Every grain has the same orientation (degrees).
    Uniform {
        /// `theta` in degrees.
        theta_deg: f64,
    },
    /// Each grain draws its own orientation uniformly in `[0, 360 / N_lobe)`.
    Random {
        /// The configuration's seed.
        seed: u64,
    },
}

impl OrientationProtocol {
    /// The protocol with a uniform angle reduced modulo `design`'s symmetry
    /// period ([`Design::reduced_angle_deg`]): the same simulation, in its
    /// canonical form. Random protocols already draw within one period.
    pub fn reduced(self, design: &Design) -> Self {
        match self {
            OrientationProtocol::Uniform { theta_deg } => OrientationProtocol::Uniform {
                theta_deg: design.reduced_angle_deg(theta_deg),
            },
            random => random,
        }
    }
}

/// The orientations (radians) of every grain of a cell.
#[derive(Debug, Clone, PartialEq)]
pub struct Orientations(pub Vec<f64>);

impl Orientations {
    /// Orientations of `n_grains` grains of `design` under `protocol`.
    pub fn new(protocol: OrientationProtocol, design: &Design, n_grains: usize) -> Self {
        match protocol {
            OrientationProtocol::Uniform { theta_deg } => {
                Orientations(vec![design.reduced_angle_deg(theta_deg).to_radians(); n_grains])
            }
            OrientationProtocol::Random { seed } => {
                let mut key = [0u8; 32];
                key[..8].copy_from_slice(&seed.to_le_bytes());
                let mut rng = ChaCha8Rng::from_seed(key);
                let period = design.symmetry_period();
                Orientations(
                    (0..n_grains)
                        .map(|_| period * ((rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)))
                        .collect(),
                )
            }
        }
    }

    /// Orientations in degrees.
    pub fn degrees(&self) -> Vec<f64> {
        self.0.iter().map(|t| t.to_degrees()).collect()
    }
}
