//! A picture of the undeformed shear cell: every grain with its void at its
//! own orientation, the platen disks and the walls.

use crate::error::Result;
use crate::geometry::{rotate, CellLayout, GrainShape, Orientations};
use crate::io::svg::SvgCanvas;
use crate::mesh::MeshParams;

/// Draws the cell `layout` of grains of `shape` at `orientations` (radians,
/// one per grain in lattice order) as an SVG document.
pub fn cell_svg(
    layout: &CellLayout,
    shape: &GrainShape,
    orientations: &Orientations,
    mesh: &MeshParams,
) -> Result<String> {
    let r = layout.radius_m;
    let lx = layout.width_m();
    let pitch = layout.row_pitch_m();
    let top_y = layout.rows as f64 * pitch;
    let mut c = SvgCanvas::new([-r, -pitch - r], [lx + r, top_y + 1.6 * r], 0.2 * r);
    // The reference void polygon, rotated per grain: the same discretisation
    // the meshes use.
    let (_, void_ref) = shape.void_polygon(0.0, &mesh.void_tolerance(shape))?;
    let n_outer = mesh.outer_segments(r);
    let outer: Vec<_> = (0..n_outer)
        .map(|k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / n_outer as f64;
            [r * a.cos(), r * a.sin()]
        })
        .collect();
    for (centre, &theta) in layout.grain_centres().iter().zip(&orientations.0) {
        let place = |p: &[f64; 2]| {
            let q = rotate(*p, theta);
            [q[0] + centre[0], q[1] + centre[1]]
        };
        let o: Vec<_> = outer.iter().map(place).collect();
        let v: Vec<_> = void_ref.iter().map(place).collect();
        c.rings(&[&o, &v], "#f3e6c8", "#333", 0.04);
        // A tick from the centre along theta shows the orientation.
        c.line(
            *centre,
            [centre[0] + 0.45 * r * theta.cos(), centre[1] + 0.45 * r * theta.sin()],
            "#1f5fbf",
            0.08,
        );
    }
    for d in layout.bottom_platen().iter().chain(layout.top_platen().iter()) {
        c.circle(d.centre, d.radius_m, "#bbb", "#333", 0.04);
    }
    let bottom = -pitch - r;
    for x in layout.walls_x() {
        c.line([x, bottom], [x, top_y + r], "#000", 0.3);
    }
    c.text(
        [0.0, top_y + 1.4 * r],
        0.6 * r * 1e3 / 2.0,
        &format!(
            "{} grains ({} x {}), {}, Lx = {:.1} mm, H = {:.2} mm",
            layout.n_grains(),
            layout.columns,
            layout.rows,
            shape.design.label(),
            lx * 1e3,
            layout.height_m() * 1e3
        ),
    );
    Ok(c.finish())
}
