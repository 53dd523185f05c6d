//! metagrain: finite-element virtual shear experiments on 2D rubber
//! "metagrains" (annular grains whose void is an area-preserving sinusoidal
//! perturbation of a circle), and a resumable campaign runner around them.
//!
//! SI units inside (metres, pascals, seconds, newtons per metre of depth);
//! specs and reports may give the design amplitude `A` in units of `R`, as
//! PROTOCOL.md does. See README.md for the conventions and the architecture.

pub mod analysis;
pub mod bench;
pub mod campaign;
pub mod cli;
pub mod contact;
pub mod error;
pub mod experiment;
pub mod fem;
pub mod geometry;
pub mod io;
pub mod mesh;
pub mod report;
pub mod study;

pub use error::{Error, Result};
