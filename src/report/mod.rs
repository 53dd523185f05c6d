//! Reports: figures and pictures. For now, the picture of a shear cell and
//! snapshots of a deforming cell for ParaView.

mod cell;
pub mod snapshot;

pub use cell::cell_svg;
