//! Reports: figures and pictures. For now, the picture of a shear cell.

mod cell;

pub use cell::cell_svg;
