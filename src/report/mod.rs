//! Reports: the figures of a campaign store, the picture of a shear cell,
//! and snapshots of a deforming cell for ParaView.

mod cell;
pub mod figures;
mod network;
pub mod snapshot;

pub use cell::cell_svg;
pub use figures::{report, Figure, Point, Series};
pub use network::{caption, network_svg};
