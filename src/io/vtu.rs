//! A VTK XML UnstructuredGrid (`.vtu`) writer, ASCII.
//!
//! Written by hand: the format needed here (points, triangles, point and
//! cell data arrays) is a few dozen lines of XML, and the one Rust VTK crate
//! (vtkio 0.6) pulls in dependencies that future Rust versions reject.

use std::fmt::Write;

use crate::geometry::Point;

/// VTK cell type of a 3-node triangle.
pub const VTK_TRIANGLE: u8 = 5;
/// VTK cell type of a 6-node (quadratic) triangle.
pub const VTK_QUADRATIC_TRIANGLE: u8 = 22;

/// A data array attached to points or cells.
pub struct DataArray<'a> {
    /// Array name shown in ParaView.
    pub name: &'a str,
    /// Components per tuple (1 scalar, 3 vector).
    pub components: usize,
    /// Values, `components` per point (or cell).
    pub values: &'a [f64],
}

/// An unstructured grid of one cell type, in the plane (`z = 0`).
pub struct UnstructuredGrid<'a> {
    /// Point coordinates (m).
    pub points: &'a [Point],
    /// Cells as node lists (3 or 6 nodes, VTK ordering).
    pub cells: &'a [Vec<usize>],
    /// VTK cell type of every cell.
    pub cell_type: u8,
    /// Point data arrays.
    pub point_data: Vec<DataArray<'a>>,
    /// Cell data arrays.
    pub cell_data: Vec<DataArray<'a>>,
}

impl UnstructuredGrid<'_> {
    /// The grid as a `.vtu` document.
    pub fn to_xml(&self) -> String {
        let mut s = String::new();
        s.push_str("<?xml version=\"1.0\"?>\n");
        s.push_str("<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">\n");
        s.push_str("  <UnstructuredGrid>\n");
        let _ = writeln!(
            s,
            "    <Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">",
            self.points.len(),
            self.cells.len()
        );
        s.push_str("      <Points>\n        <DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n");
        for p in self.points {
            let _ = writeln!(s, "          {:e} {:e} 0", p[0], p[1]);
        }
        s.push_str("        </DataArray>\n      </Points>\n      <Cells>\n");
        s.push_str("        <DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n");
        for c in self.cells {
            s.push_str("          ");
            for (k, i) in c.iter().enumerate() {
                if k > 0 {
                    s.push(' ');
                }
                let _ = write!(s, "{i}");
            }
            s.push('\n');
        }
        s.push_str("        </DataArray>\n        <DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n");
        let mut off = 0;
        for c in self.cells {
            off += c.len();
            let _ = writeln!(s, "          {off}");
        }
        s.push_str("        </DataArray>\n        <DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n");
        for _ in self.cells {
            let _ = writeln!(s, "          {}", self.cell_type);
        }
        s.push_str("        </DataArray>\n      </Cells>\n");
        write_data(&mut s, "PointData", &self.point_data);
        write_data(&mut s, "CellData", &self.cell_data);
        s.push_str("    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
        s
    }
}

fn write_data(s: &mut String, tag: &str, arrays: &[DataArray]) {
    if arrays.is_empty() {
        return;
    }
    let _ = writeln!(s, "      <{tag}>");
    for a in arrays {
        let _ = writeln!(
            s,
            "        <DataArray type=\"Float64\" Name=\"{}\" NumberOfComponents=\"{}\" format=\"ascii\">",
            a.name, a.components
        );
        for chunk in a.values.chunks(a.components.max(1)) {
            s.push_str("          ");
            for (k, v) in chunk.iter().enumerate() {
                if k > 0 {
                    s.push(' ');
                }
                let _ = write!(s, "{v:e}");
            }
            s.push('\n');
        }
        s.push_str("        </DataArray>\n");
    }
    let _ = writeln!(s, "      </{tag}>");
}
