//! Contact between grains, the platen disks and the walls: detection (a
//! broad phase over bodies, then one narrow-phase kernel per contact kind)
//! and enforcement (penalty or augmented Lagrangian, Coulomb friction by
//! return mapping). Knows nothing of campaigns or of how grains are solved.
//!
//! Every contact is a slave node of a grain's outer boundary against a
//! master: a segment of another grain's outer boundary (two passes, so
//! neither grain is master), a rigid platen disk, or a wall. A contact's
//! kinematics are its gap `g` (negative when penetrating), its unit normal `n`
//! (from the master towards the slave), its tangent `t = (-n_y, n_x)` and the
//! weights `w_k` of its nodes: `dg = sum_k w_k n . dx_k` and the slip
//! increment `ds = sum_k w_k t . dx_k` (slave `w = 1`; a segment's ends
//! `-(1 - xi)` and `-xi`; the top platen `-1`).
//!
//! The normal force is `lambda = eps_n l (-g)` for `g < 0` (penalty), with `l`
//! the slave node's tributary boundary length and `eps_n` a pressure per
//! unit penetration (Pa/m), so a contact pressure penetrates by
//! `p / eps_n` whatever the mesh. Forces are per metre of depth.

mod broad_phase;
mod friction;
mod node_disk;
mod node_segment;
mod node_wall;

pub use broad_phase::{candidate_pairs, BodyBox};
pub use friction::{consistent, frozen, return_map, FrictionOutcome, FrictionState, STICK_CAP};
pub use node_disk::node_disk;
pub use node_segment::{node_boundary, node_segment};
pub use node_wall::node_wall;

use crate::error::{Error, Result};
use crate::geometry::Point;

/// What a slave node touches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
pub enum Master {
    /// The outer boundary of grain `j`.
    Grain(u32),
    /// Disk `k` of the bottom platen.
    BottomDisk(u32),
    /// Disk `k` of the top platen.
    TopDisk(u32),
    /// The wall at `x = 0`.
    LeftWall,
    /// The wall at `x = Lx`.
    RightWall,
}

/// Identity of a node contact, stable across steps (for friction history).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
pub struct ContactId {
    /// Slave grain.
    pub grain: u32,
    /// Position of the slave node in its grain's outer loop.
    pub pos: u32,
    /// What it touches.
    pub master: Master,
}

/// A node of a contact: a grain's outer-boundary node, the top platen (a
/// rigid body), or something fixed (bottom platen, walls).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyNode {
    /// Node at position `pos` of grain `grain`'s outer loop.
    Grain {
        /// Grain index.
        grain: u32,
        /// Position in the outer loop.
        pos: u32,
    },
    /// The top platen's rigid translation.
    TopPlaten,
    /// A fixed body: contributes no DOF.
    Fixed,
}

/// The kinematics of one node contact at the current configuration.
#[derive(Debug, Clone, Copy)]
pub struct Contact {
    /// Identity.
    pub id: ContactId,
    /// Gap (m), negative when penetrating.
    pub gap: f64,
    /// Unit normal from master towards slave.
    pub normal: Point,
    /// Unit tangent `(-n_y, n_x)`.
    pub tangent: Point,
    /// The nodes (slave first) and their weights; `n_nodes` are used.
    pub nodes: [BodyNode; 3],
    /// Weights `w_k`.
    pub weights: [f64; 3],
    /// Number of nodes used.
    pub n_nodes: usize,
    /// Tributary boundary length of the slave node (m).
    pub tributary_m: f64,
}

/// How contact is enforced.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Enforcement {
    /// Pure penalty.
    Penalty,
    /// Augmented Lagrangian (Uzawa, Simo and Laursen 1992): multipliers are
    /// updated after each converged Newton solve until the worst penetration
    /// is below `tolerance` times the element size.
    AugmentedLagrangian {
        /// Penetration tolerance relative to the element size.
        tolerance: f64,
    },
}

/// Contact parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ContactParams {
    /// Normal penalty as a multiple of `E / h` (h the element size): the
    /// penalty pressure per unit penetration is `eps_n = factor E / h`.
    /// Default 1000, so a contact pressure `p` penetrates by `p h / (1000 E)`.
    pub penalty_factor: f64,
    /// Coulomb coefficient `mu_p` of every pair. Default 0.001.
    pub friction: f64,
    /// Tangential (stick) penalty as a fraction of the normal one. Default
    /// 0.01: sticking contacts creep elastically by `tau / eps_t`, and the
    /// Newton tolerance resolves the friction cone even at `mu = 0.001`.
    pub tangential_ratio: f64,
    /// Penalty or augmented Lagrangian.
    pub enforcement: Enforcement,
}

impl Default for ContactParams {
    fn default() -> Self {
        ContactParams {
            penalty_factor: 1000.0,
            friction: 0.001,
            tangential_ratio: 0.01,
            enforcement: Enforcement::Penalty,
        }
    }
}

impl ContactParams {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        if !self.penalty_factor.is_finite() || self.penalty_factor <= 0.0 || self.penalty_factor > 1e8 {
            return Err(Error::invalid(
                "penalty factor",
                self.penalty_factor,
                "a number in (0, 1e8], multiple of E/h",
            ));
        }
        if !self.friction.is_finite() || self.friction < 0.0 || self.friction > 10.0 {
            return Err(Error::invalid(
                "friction mu",
                self.friction,
                "a coefficient from 0 to 10",
            ));
        }
        if !self.tangential_ratio.is_finite() || self.tangential_ratio <= 0.0 || self.tangential_ratio > 1.0 {
            return Err(Error::invalid(
                "tangential penalty ratio",
                self.tangential_ratio,
                "a fraction in (0, 1] of the normal penalty",
            ));
        }
        if let Enforcement::AugmentedLagrangian { tolerance } = self.enforcement {
            if !tolerance.is_finite() || tolerance <= 0.0 || tolerance >= 1.0 {
                return Err(Error::invalid(
                    "augmented-Lagrangian tolerance",
                    tolerance,
                    "a fraction of the element size in (0, 1)",
                ));
            }
        }
        Ok(())
    }
}
