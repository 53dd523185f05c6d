//! A mesh as a picture (SVG) and as a VTK unstructured grid (VTU).

use super::GrainMesh;
use crate::io::svg::SvgCanvas;
use crate::io::vtu::{DataArray, UnstructuredGrid, VTK_TRIANGLE};

impl GrainMesh {
    /// An SVG drawing of the mesh: the triangles, the outer loop in blue and
    /// the void loop in red.
    pub fn to_svg(&self) -> String {
        let r = self.shape.radius_m;
        let mut c = SvgCanvas::new([-r, -r], [r, r], 0.05 * r);
        c.rings(&[&self.outer_polygon(), &self.void_polygon()], "#f3e6c8", "none", 0.0);
        let w = 0.1 * self.params.size_m * 1e3;
        c.triangles(&self.nodes, &self.triangles, "#555", w.min(0.02));
        c.rings(&[&self.outer_polygon()], "none", "#1f5fbf", 2.0 * w.min(0.02));
        c.rings(&[&self.void_polygon()], "none", "#c0392b", 2.0 * w.min(0.02));
        c.finish()
    }

    /// The mesh as a `.vtu` document, with the cell data `area_m2` and the
    /// point data `boundary` (1 outer, 2 void, 0 interior).
    pub fn to_vtu(&self) -> String {
        let cells: Vec<Vec<usize>> = self.triangles.iter().map(|t| t.to_vec()).collect();
        let areas: Vec<f64> = (0..self.triangles.len()).map(|t| self.triangle_area(t)).collect();
        let mut tag = vec![0.0; self.nodes.len()];
        for &i in &self.outer_loop {
            tag[i] = 1.0;
        }
        for &i in &self.void_loop {
            tag[i] = 2.0;
        }
        UnstructuredGrid {
            points: &self.nodes,
            cells: &cells,
            cell_type: VTK_TRIANGLE,
            point_data: vec![DataArray {
                name: "boundary",
                components: 1,
                values: &tag,
            }],
            cell_data: vec![DataArray {
                name: "area_m2",
                components: 1,
                values: &areas,
            }],
        }
        .to_xml()
    }
}
