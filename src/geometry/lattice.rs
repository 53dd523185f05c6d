//! The hexagonal shear cell of PROTOCOL.md section 2: `c` columns and `r`
//! rows (odd) of grains, two vertical walls and two platens of rigid disks.
//!
//! Row `j` (0-based, bottom to top) has its centres at `y = j sqrt(3) R`;
//! even rows hold `c` grains at `x = (2i + 1) R`, odd rows `c - 1` grains at
//! `x = (2i + 2) R`. Walls at `x = 0` and `x = Lx = 2 c R`; the bottom platen
//! is `c + 1` disks of radius `R` at `x = 2 k R`, `y = -sqrt(3) R`; the top
//! platen the same disks at `y = r sqrt(3) R`. Grains are numbered row by row,
//! bottom to top, left to right; that order is also the order in which random
//! orientations are drawn.

use super::Point;
use crate::error::{Error, Result};

/// The system sizes of the paper: `(N_grain, columns, rows)`.
pub const NAMED_SIZES: [(usize, usize, usize); 4] = [(1, 1, 1), (5, 2, 3), (39, 6, 7), (137, 11, 13)];

/// A rigid disk of a platen.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Disk {
    /// Centre (m).
    pub centre: Point,
    /// Radius (m).
    pub radius_m: f64,
}

/// The undeformed layout of a shear cell.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CellLayout {
    /// Number of columns `c` (grains in an even row), >= 1.
    pub columns: usize,
    /// Number of rows `r`, odd, >= 1.
    pub rows: usize,
    /// Grain (and platen disk) radius `R` (m).
    pub radius_m: f64,
}

/// Largest number of columns or rows accepted: a guard against typos.
const MAX_DIM: usize = 1000;

impl CellLayout {
    /// A cell of `columns x rows` grains of radius `radius_m`.
    pub fn new(columns: usize, rows: usize, radius_m: f64) -> Result<Self> {
        if columns == 0 || columns > MAX_DIM {
            return Err(Error::invalid(
                "columns",
                columns,
                format!("an integer from 1 to {MAX_DIM}"),
            ));
        }
        if rows % 2 == 0 || rows > MAX_DIM {
            return Err(Error::invalid(
                "rows",
                rows,
                format!("an odd integer from 1 to {MAX_DIM}"),
            ));
        }
        if !radius_m.is_finite() || radius_m <= 0.0 {
            return Err(Error::invalid("radius R", radius_m, "a finite length > 0 in metres"));
        }
        Ok(CellLayout {
            columns,
            rows,
            radius_m,
        })
    }

    /// The cell of a named system size (1, 5, 39 or 137 grains).
    pub fn named(n_grains: usize, radius_m: f64) -> Result<Self> {
        match NAMED_SIZES.iter().find(|s| s.0 == n_grains) {
            Some(&(_, c, r)) => Self::new(c, r, radius_m),
            None => Err(Error::invalid(
                "grains",
                n_grains,
                "one of the named sizes 1, 5, 39, 137 (or give --columns and --rows)",
            )),
        }
    }

    /// Number of grains, `c (r + 1) / 2 + (c - 1)(r - 1) / 2`.
    pub fn n_grains(&self) -> usize {
        let even_rows = self.rows.div_ceil(2);
        let odd_rows = self.rows / 2;
        self.columns * even_rows + (self.columns - 1) * odd_rows
    }

    /// Vertical distance between rows, `sqrt(3) R` (m).
    pub fn row_pitch_m(&self) -> f64 {
        3f64.sqrt() * self.radius_m
    }

    /// Grain centres (m), row by row, bottom to top, left to right.
    pub fn grain_centres(&self) -> Vec<Point> {
        let r = self.radius_m;
        let mut out = Vec::with_capacity(self.n_grains());
        for j in 0..self.rows {
            let y = j as f64 * self.row_pitch_m();
            if j % 2 == 0 {
                out.extend((0..self.columns).map(|i| [(2 * i + 1) as f64 * r, y]));
            } else {
                out.extend((0..self.columns - 1).map(|i| [(2 * i + 2) as f64 * r, y]));
            }
        }
        out
    }

    /// Row index of each grain, in the order of [`Self::grain_centres`].
    pub fn grain_rows(&self) -> Vec<usize> {
        (0..self.rows)
            .flat_map(|j| std::iter::repeat_n(j, if j % 2 == 0 { self.columns } else { self.columns - 1 }))
            .collect()
    }

    /// Cell width `Lx = 2 c R` (m); the walls stand at `x = 0` and `x = Lx`.
    pub fn width_m(&self) -> f64 {
        2.0 * self.columns as f64 * self.radius_m
    }

    /// x of the two walls (m).
    pub fn walls_x(&self) -> [f64; 2] {
        [0.0, self.width_m()]
    }

    /// Undeformed cell height `H = (r + 1) sqrt(3) R` (m): the distance
    /// between the centre lines of the two platens.
    pub fn height_m(&self) -> f64 {
        (self.rows + 1) as f64 * self.row_pitch_m()
    }

    /// The `c + 1` disks of the fixed bottom platen, left to right.
    pub fn bottom_platen(&self) -> Vec<Disk> {
        self.platen_at(-self.row_pitch_m())
    }

    /// The `c + 1` disks of the top platen in its undeformed position.
    pub fn top_platen(&self) -> Vec<Disk> {
        self.platen_at(self.rows as f64 * self.row_pitch_m())
    }

    fn platen_at(&self, y: f64) -> Vec<Disk> {
        (0..=self.columns)
            .map(|k| Disk {
                centre: [2.0 * k as f64 * self.radius_m, y],
                radius_m: self.radius_m,
            })
            .collect()
    }
}
