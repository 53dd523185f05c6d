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

impl Contact {
    /// The gap at the nodes' positions `x`, with this contact's geometry
    /// (normal, nodes, weights) held where its nodes were at `at`:
    /// `g + sum_k w_k n . (x_k - at_k)`. Exact at `at` and for any common
    /// translation of the nodes; off the exact gap by terms of second
    /// order in their motion (the turn of the normal, the slide of the
    /// slave along the segment).
    pub fn linearised_gap(&self, at: &[Point; 3], x: &[Point; 3]) -> f64 {
        let mut gap = self.gap;
        for k in 0..self.n_nodes {
            let d = [x[k][0] - at[k][0], x[k][1] - at[k][1]];
            gap += self.weights[k] * (self.normal[0] * d[0] + self.normal[1] * d[1]);
        }
        gap
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The gap at `x` as the exact kinematics give it, against the
    /// segment of the master `x[1] -> x[2]` (`disk`: a disk of radius `r`
    /// centred at `x[1]` instead).
    fn exact(x: &[Point; 3], disk: Option<f64>) -> f64 {
        let id = ContactId {
            grain: 0,
            pos: 0,
            master: Master::Grain(1),
        };
        let slave = BodyNode::Grain { grain: 0, pos: 0 };
        match disk {
            Some(r) => {
                node_disk(id, slave, x[0], x[1], r, BodyNode::TopPlaten, 1.0, 1.0)
                    .unwrap()
                    .gap
            }
            None => node_segment(x[0], x[1], x[2], 1.0).unwrap().0,
        }
    }

    /// A contact's linearised gap is its gap where it was linearised, is
    /// exact for a common translation of its nodes, and is off the exact
    /// gap by a second-order term of the nodes' motion: halving the motion
    /// quarters the difference (node on a segment of a 5 mm circle cut
    /// into 240, and node on a 2.5 mm disk, each node moving its own way).
    #[test]
    fn a_linearised_gap_is_exact_at_its_point_and_second_order_off_it() {
        let r = 5e-3;
        let seg = |k: f64| {
            let a = -std::f64::consts::TAU * k / 240.0;
            [r * a.cos(), r * a.sin()]
        };
        // A slave node 1 um inside the segment's outward side, a third along it.
        let (x1, x2) = (seg(0.0), seg(1.0));
        let (_, n, _) = node_segment([0.0; 2], x1, x2, 1e9).unwrap();
        let mid = [x1[0] + (x2[0] - x1[0]) / 3.0, x1[1] + (x2[1] - x1[1]) / 3.0];
        let on_segment = [[mid[0] - 1e-6 * n[0], mid[1] - 1e-6 * n[1]], x1, x2];
        let d = 2.5e-3 - 1e-6;
        let on_disk = [[d * 0.04f64.cos(), d * 0.04f64.sin()], [0.0, 0.0], [0.0, 0.0]];
        let motion = [[3e-6, -1e-6], [-2e-6, 2.5e-6], [1e-6, 4e-6]];
        for (at, disk) in [(on_segment, None), (on_disk, Some(2.5e-3))] {
            let g0 = exact(&at, disk);
            let (slave, master) = (BodyNode::Grain { grain: 0, pos: 0 }, BodyNode::TopPlaten);
            let contact = match disk {
                Some(r) => node_disk(
                    ContactId {
                        grain: 0,
                        pos: 0,
                        master: Master::TopDisk(0),
                    },
                    slave,
                    at[0],
                    at[1],
                    r,
                    master,
                    1.0,
                    1.0,
                )
                .unwrap(),
                None => {
                    let (g, n, xi) = node_segment(at[0], at[1], at[2], 1.0).unwrap();
                    Contact {
                        id: ContactId {
                            grain: 0,
                            pos: 0,
                            master: Master::Grain(1),
                        },
                        gap: g,
                        normal: n,
                        tangent: [-n[1], n[0]],
                        nodes: [
                            slave,
                            BodyNode::Grain { grain: 1, pos: 0 },
                            BodyNode::Grain { grain: 1, pos: 1 },
                        ],
                        weights: [1.0, -(1.0 - xi), -xi],
                        n_nodes: 3,
                        tributary_m: 1.0,
                    }
                }
            };
            assert!(g0 < 0.0, "the node penetrates: gap {g0:e}");
            assert_eq!(contact.linearised_gap(&at, &at), g0);
            let moved = |t: f64, motion: &[[f64; 2]; 3]| -> [Point; 3] {
                std::array::from_fn(|k| [at[k][0] + t * motion[k][0], at[k][1] + t * motion[k][1]])
            };
            // A common translation of 10 um: exact to round-off.
            let shift = [[1e-5, -7e-6]; 3];
            let x = moved(1.0, &shift);
            let off = (contact.linearised_gap(&at, &x) - exact(&x, disk)).abs();
            assert!(off <= 1e-18, "translated: off by {off:e} m");
            // Each node its own way: second order.
            let off = |t: f64| {
                let x = moved(t, &motion);
                (contact.linearised_gap(&at, &x) - exact(&x, disk)).abs()
            };
            let (e1, e2) = (off(1.0), off(0.5));
            // The second-order scale: the nodes' relative motion squared
            // over the length it turns the normal on (segment, radius).
            let rel = (motion[0][0] - motion[1][0]).hypot(motion[0][1] - motion[1][1]);
            let length = match disk {
                Some(r) => r,
                None => (x2[0] - x1[0]).hypot(x2[1] - x1[1]),
            };
            let scale = rel * rel / length;
            assert!(e1 > 0.0 && e1 < scale, "off by {e1:e} m, against {scale:e} m");
            let ratio = e1 / e2;
            assert!(
                (3.8..4.2).contains(&ratio),
                "halving the motion divides the difference by {ratio}"
            );
        }
    }
}
