//! `metagrain mesh` and `metagrain cell`.

use std::path::PathBuf;

use clap::Args;

use crate::error::{Error, Result};
use crate::geometry::{CellLayout, Design, GrainShape, OrientationProtocol, Orientations};
use crate::io::write_atomic;
use crate::mesh::{GrainMesh, MeshParams};

/// The grain design and size, shared by the commands that make grains.
#[derive(Debug, Args)]
pub struct DesignArgs {
    /// Number of lobes N_lobe of the void (0 for the reference donut).
    #[arg(long, default_value_t = 0)]
    pub lobes: u32,
    /// Lobe amplitude A in units of R (0 for the donut; 0.16 with 2 lobes is the peanut).
    #[arg(long, default_value_t = 0.0)]
    pub amplitude: f64,
    /// Outer grain radius R in mm.
    #[arg(long, default_value_t = 5.0, value_name = "MM")]
    pub radius: f64,
    /// Target element size in the bulk, in mm; the outer boundary is cut
    /// finer (see --outer-resolution) and the void too (at most half this,
    /// and 3 segments per lobe width).
    #[arg(long, default_value_t = 0.5, value_name = "MM")]
    pub size: f64,
    /// Outer-boundary segments per mesh size: the outer circle is cut into
    /// segments of about size / outer-resolution (a multiple of 12 of them).
    #[arg(long, default_value_t = 4.0)]
    pub outer_resolution: f64,
}

impl DesignArgs {
    /// The grain shape and mesh parameters, validated.
    pub fn shape_and_mesh(&self) -> Result<(GrainShape, MeshParams)> {
        let design = Design::new(self.lobes, self.amplitude)?;
        let shape = GrainShape::new(design, self.radius * 1e-3)?;
        let params = MeshParams {
            outer_resolution: self.outer_resolution,
            ..MeshParams::with_size(self.size * 1e-3)
        };
        params.validate(shape.radius_m)?;
        Ok((shape, params))
    }
}

/// Arguments of `metagrain mesh`.
#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct MeshArgs {
    #[command(flatten)]
    design: DesignArgs,
    /// Orientation theta of the grain in degrees (the reference mesh rotated).
    #[arg(long, default_value_t = 0.0, value_name = "DEG")]
    theta: f64,
    /// Write an SVG drawing of the mesh to FILE.
    #[arg(long, value_name = "FILE")]
    svg: Option<PathBuf>,
    /// Write the mesh as a VTK unstructured grid (.vtu, for ParaView) to FILE.
    #[arg(long, value_name = "FILE")]
    vtu: Option<PathBuf>,
    /// Print the quality summary as one JSON object.
    #[arg(long)]
    json: bool,
}

/// `metagrain mesh`.
pub fn mesh(a: MeshArgs) -> Result<()> {
    if !a.theta.is_finite() {
        return Err(Error::invalid("--theta", a.theta, "a finite angle in degrees"));
    }
    let (shape, params) = a.design.shape_and_mesh()?;
    let start = std::time::Instant::now();
    let mesh = GrainMesh::reference(&shape, &params)?.rotated(a.theta.to_radians());
    let mesh_s = start.elapsed().as_secs_f64();
    let q = mesh.quality();
    if let Some(p) = &a.svg {
        write_atomic(p, mesh.to_svg().as_bytes())?;
    }
    if let Some(p) = &a.vtu {
        write_atomic(p, mesh.to_vtu().as_bytes())?;
    }
    if a.json {
        let mut v = serde_json::to_value(&q).expect("quality serialises");
        v["lobes"] = shape.design.lobes().into();
        v["amplitude_r"] = shape.design.amplitude_r().into();
        v["theta_deg"] = a.theta.into();
        v["size_mm"] = a.design.size.into();
        v["radius_mm"] = a.design.radius.into();
        v["mesh_s"] = mesh_s.into();
        println!("{v}");
    } else {
        println!(
            "grain          {} (R = {} mm, theta = {} deg)",
            shape.design.label(),
            a.design.radius,
            a.theta
        );
        println!("nodes          {}", q.nodes);
        println!("triangles      {}", q.triangles);
        println!("min angle      {:.2} deg", q.min_angle_deg);
        println!(
            "worst aspect   {:.3} (radius ratio R/2r, 1 = equilateral)",
            q.max_radius_ratio
        );
        println!(
            "edges          {:.4} to {:.4} mm",
            q.min_edge_m * 1e3,
            q.max_edge_m * 1e3
        );
        println!(
            "void area      {:.6} mm^2 (target 0.36 pi R^2 = {:.6} mm^2, rel. error {:+.3e})",
            q.void_area_m2 * 1e6,
            shape.void_area_target() * 1e6,
            q.void_area_rel_error
        );
        println!(
            "solid area     {:.6} mm^2 (rel. error {:+.3e})",
            q.solid_area_m2 * 1e6,
            q.solid_area_rel_error
        );
        println!("outer boundary {} nodes", q.outer_boundary_nodes);
        println!("void boundary  {} nodes", q.void_boundary_nodes);
        println!("meshed in      {:.3} s", mesh_s);
    }
    Ok(())
}

/// The system size: a named size or columns x rows.
#[derive(Debug, Args)]
pub struct SizeArgs {
    /// Named system size: 1, 5, 39 or 137 grains.
    #[arg(long, conflicts_with_all = ["columns", "rows"], required_unless_present_all = ["columns", "rows"])]
    pub grains: Option<usize>,
    /// Number of columns c (grains in an even row).
    #[arg(long, requires = "rows")]
    pub columns: Option<usize>,
    /// Number of rows r (odd).
    #[arg(long, requires = "columns")]
    pub rows: Option<usize>,
}

impl SizeArgs {
    /// The cell layout for grains of radius `radius_m`.
    pub fn layout(&self, radius_m: f64) -> Result<CellLayout> {
        match (self.grains, self.columns, self.rows) {
            (Some(n), _, _) => CellLayout::named(n, radius_m),
            (None, Some(c), Some(r)) => CellLayout::new(c, r, radius_m),
            _ => Err(Error::invalid(
                "--grains",
                "(missing)",
                "a named size, or --columns and --rows",
            )),
        }
    }
}

/// Arguments of `metagrain cell`.
#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct CellArgs {
    #[command(flatten)]
    size: SizeArgs,
    #[command(flatten)]
    design: DesignArgs,
    /// Uniform orientation: every grain at theta degrees.
    #[arg(long, value_name = "DEG", conflicts_with = "seed", required_unless_present = "seed")]
    theta: Option<f64>,
    /// Random orientations from this seed (each grain uniform in [0, 360/N_lobe) degrees).
    #[arg(long)]
    seed: Option<u64>,
    /// Write the drawing to FILE.
    #[arg(long, value_name = "FILE")]
    svg: PathBuf,
}

/// `metagrain cell`.
pub fn cell(a: CellArgs) -> Result<()> {
    let (shape, params) = a.design.shape_and_mesh()?;
    let layout = a.size.layout(shape.radius_m)?;
    let protocol = match (a.theta, a.seed) {
        (Some(t), _) if !t.is_finite() => return Err(Error::invalid("--theta", t, "a finite angle in degrees")),
        (Some(t), _) => OrientationProtocol::Uniform { theta_deg: t },
        (None, Some(s)) => OrientationProtocol::Random { seed: s },
        (None, None) => return Err(Error::invalid("--theta", "(missing)", "--theta DEG or --seed S")),
    };
    let orientations = Orientations::new(protocol, &shape.design, layout.n_grains());
    let svg = crate::report::cell_svg(&layout, &shape, &orientations, &params)?;
    write_atomic(&a.svg, svg.as_bytes())?;
    println!(
        "{} grains ({} columns x {} rows), Lx = {:.3} mm, H = {:.3} mm; wrote {}",
        layout.n_grains(),
        layout.columns,
        layout.rows,
        layout.width_m() * 1e3,
        layout.height_m() * 1e3,
        a.svg.display()
    );
    let deg = orientations.degrees();
    let shown: Vec<String> = deg.iter().take(8).map(|d| format!("{d:.3}")).collect();
    println!(
        "theta (deg)    {}{}",
        shown.join(" "),
        if deg.len() > 8 { " ..." } else { "" }
    );
    Ok(())
}
