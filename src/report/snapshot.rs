//! The deformed cell for ParaView: one VTU of every grain's deformed mesh
//! (point data `displacement`, cell data stresses and the grain index) and
//! one VTU of the contact forces (a vertex per node contact, point data
//! `force` on the slave grain and `gap`), plus `.pvd` collections that step
//! through a run.

use std::fmt::Write;
use std::path::{Path, PathBuf};

use crate::error::Result;
use crate::experiment::{ContactForce, Scene};
use crate::fem::element::stress_from_strain;
use crate::fem::ElementOrder;
use crate::geometry::rotate;
use crate::io::vtu::{DataArray, UnstructuredGrid, VTK_QUADRATIC_TRIANGLE, VTK_TRIANGLE};
use crate::io::write_atomic;

/// VTK cell type of a vertex.
const VTK_VERTEX: u8 = 1;

/// The deformed grains of `scene` as a `.vtu` document.
pub fn grains_vtu(scene: &Scene) -> Result<String> {
    let model = &scene.design.model;
    let s = &model.space;
    let (mut points, mut disp, mut cells) = (Vec::new(), Vec::new(), Vec::new());
    let (mut sxx, mut syy, mut sxy, mut grain_id) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (g, grain) in scene.grains.iter().enumerate() {
        let base = points.len();
        for (i, x) in s.nodes.iter().enumerate() {
            let u = [grain.state.u[2 * i], grain.state.u[2 * i + 1]];
            let q = rotate([x[0] + u[0], x[1] + u[1]], grain.theta);
            points.push([grain.centre[0] + q[0], grain.centre[1] + q[1]]);
            let d = rotate(u, grain.theta);
            disp.extend([d[0], d[1], 0.0]);
        }
        for e in 0..s.n_elements() {
            cells.push(s.element(e).iter().map(|&i| base + i).collect::<Vec<_>>());
            let sig = stress_from_strain(&model.material, model.strain(e, &grain.state.u, [1.0 / 3.0; 3])?);
            // Rotate the stress tensor into the global frame.
            let (sn, c) = grain.theta.sin_cos();
            let (a, b, t) = (sig[0], sig[1], sig[2]);
            sxx.push(c * c * a + sn * sn * b - 2.0 * sn * c * t);
            syy.push(sn * sn * a + c * c * b + 2.0 * sn * c * t);
            sxy.push(sn * c * (a - b) + (c * c - sn * sn) * t);
            grain_id.push(g as f64);
        }
    }
    let cell_type = match s.order {
        ElementOrder::Linear => VTK_TRIANGLE,
        ElementOrder::Quadratic => VTK_QUADRATIC_TRIANGLE,
    };
    Ok(UnstructuredGrid {
        points: &points,
        cells: &cells,
        cell_type,
        point_data: vec![DataArray {
            name: "displacement",
            components: 3,
            values: &disp,
        }],
        cell_data: vec![
            DataArray {
                name: "sigma_xx",
                components: 1,
                values: &sxx,
            },
            DataArray {
                name: "sigma_yy",
                components: 1,
                values: &syy,
            },
            DataArray {
                name: "sigma_xy",
                components: 1,
                values: &sxy,
            },
            DataArray {
                name: "grain",
                components: 1,
                values: &grain_id,
            },
        ],
    }
    .to_xml())
}

/// The node contacts as a `.vtu` document of vertices at the slave nodes.
pub fn contacts_vtu(scene: &Scene, contacts: &[ContactForce]) -> String {
    let d = &scene.design;
    let (mut points, mut force, mut gap, mut cells) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for c in contacts {
        let g = &scene.grains[c.contact.id.grain as usize];
        points.push(g.position(d, c.contact.id.pos as usize, [0.0, 0.0]));
        let (n, t) = (c.contact.normal, c.contact.tangent);
        force.extend([c.lambda * n[0] - c.tau * t[0], c.lambda * n[1] - c.tau * t[1], 0.0]);
        gap.push(c.contact.gap);
        cells.push(vec![cells.len()]);
    }
    UnstructuredGrid {
        points: &points,
        cells: &cells,
        cell_type: VTK_VERTEX,
        point_data: vec![
            DataArray {
                name: "force",
                components: 3,
                values: &force,
            },
            DataArray {
                name: "gap",
                components: 1,
                values: &gap,
            },
        ],
        cell_data: vec![],
    }
    .to_xml()
}

/// Writes snapshots of a run into a folder and keeps the `.pvd` collections.
pub struct SnapshotWriter {
    dir: PathBuf,
    written: Vec<(f64, String)>,
}

impl SnapshotWriter {
    /// A writer into `dir` (created if missing).
    pub fn new(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| crate::error::Error::io(dir, e))?;
        Ok(SnapshotWriter {
            dir: dir.to_path_buf(),
            written: Vec::new(),
        })
    }

    /// Writes `cell_NNNNNN.vtu` and `contacts_NNNNNN.vtu` for step `step` at time `t`.
    pub fn write(&mut self, scene: &Scene, contacts: &[ContactForce], step: usize, t: f64) -> Result<()> {
        let stem = format!("{step:06}");
        write_atomic(
            &self.dir.join(format!("cell_{stem}.vtu")),
            grains_vtu(scene)?.as_bytes(),
        )?;
        write_atomic(
            &self.dir.join(format!("contacts_{stem}.vtu")),
            contacts_vtu(scene, contacts).as_bytes(),
        )?;
        self.written.push((t, stem));
        for kind in ["cell", "contacts"] {
            let mut s = String::from(
                "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n  <Collection>\n",
            );
            for (t, stem) in &self.written {
                let _ = writeln!(s, "    <DataSet timestep=\"{t:e}\" file=\"{kind}_{stem}.vtu\"/>");
            }
            s.push_str("  </Collection>\n</VTKFile>\n");
            write_atomic(&self.dir.join(format!("{kind}.pvd")), s.as_bytes())?;
        }
        Ok(())
    }

    /// Number of snapshots written.
    pub fn len(&self) -> usize {
        self.written.len()
    }

    /// Whether none was written.
    pub fn is_empty(&self) -> bool {
        self.written.is_empty()
    }
}
