//! A picture of a packing as it is: every grain deformed (outer boundary and
//! void), the platens where they are, and the contact-force network, one line
//! per touching pair of bodies between their centres, its width in
//! proportion to the pair's force.

use crate::contact::Master;
use crate::experiment::{pair_forces, Body, ContactForce, Scene, SimulationParams};
use crate::geometry::{rotate, Point};
use crate::io::svg::SvgCanvas;

/// The caption of a packing's picture: `prefix`, the cell and the design,
/// then the loading.
pub fn caption(prefix: &str, params: &SimulationParams) -> String {
    format!(
        "{prefix}{} grains of {}\ngamma = {:.3}, P = {} Pa, mu = {}",
        params.layout().map_or(0, |l| l.n_grains()),
        params.design.label(),
        params.protocol.gamma_max,
        params.protocol.pressure_pa,
        params.contact.friction
    )
}

/// Deformed position of node `i` of grain `g` (global frame).
fn node(scene: &Scene, g: usize, i: usize) -> Point {
    let grain = &scene.grains[g];
    let p = scene.design.model.space.nodes[i];
    let q = rotate(
        [p[0] + grain.state.u[2 * i], p[1] + grain.state.u[2 * i + 1]],
        grain.theta,
    );
    [grain.centre[0] + q[0], grain.centre[1] + q[1]]
}

/// The deformed cell with its force network, as an SVG document; `caption`
/// (lines split at newlines) goes above it.
pub fn network_svg(scene: &Scene, contacts: &[ContactForce], caption: &str) -> String {
    let layout = &scene.layout;
    let r = layout.radius_m;
    let lx = layout.width_m();
    let pitch = layout.row_pitch_m();
    let top_y = layout.rows as f64 * pitch;
    let mut c = SvgCanvas::new([-r, -pitch - r], [lx + r, top_y + 1.6 * r], 0.2 * r);
    let space = &scene.design.model.space;
    // Each grain's deformed centre: the mean of its outer boundary.
    let mut centres = Vec::with_capacity(scene.grains.len());
    for g in 0..scene.grains.len() {
        let outer: Vec<Point> = space.outer_loop.iter().map(|&i| node(scene, g, i)).collect();
        let void: Vec<Point> = space.void_loop.iter().map(|&i| node(scene, g, i)).collect();
        c.rings(&[&outer, &void], "#f3e6c8", "#666", 0.03);
        let n = outer.len() as f64;
        centres.push([
            outer.iter().map(|p| p[0]).sum::<f64>() / n,
            outer.iter().map(|p| p[1]).sum::<f64>() / n,
        ]);
    }
    for d in &scene.bottom {
        c.circle(d.centre, d.radius_m, "#bbb", "#333", 0.04);
    }
    for k in 0..scene.top_ref.len() {
        c.circle(
            scene.top_disk_centre(k, 0.0),
            scene.top_ref[k].radius_m,
            "#bbb",
            "#333",
            0.04,
        );
    }
    let [w0, w1] = layout.walls_x();
    for x in [w0, w1] {
        c.line([x, -pitch - r], [x, top_y + r], "#000", 0.3);
    }
    // The network: every pair, boundaries included.
    let pairs = pair_forces(contacts, true);
    let fmax = pairs.iter().map(|p| p.2[0].hypot(p.2[1])).fold(0.0, f64::max);
    let centre_of = |b: Body, near: Point| -> Point {
        match b {
            Body::Grain(g) => centres[g as usize],
            Body::Other(Master::BottomDisk(k)) => scene.bottom[k as usize].centre,
            Body::Other(Master::TopDisk(k)) => scene.top_disk_centre(k as usize, 0.0),
            Body::Other(Master::LeftWall) => [w0, near[1]],
            Body::Other(Master::RightWall) => [w1, near[1]],
            Body::Other(Master::Grain(g)) => centres[g as usize],
        }
    };
    let max_width_mm = 0.2 * r * 1e3;
    for (a, b, f) in &pairs {
        let mag = f[0].hypot(f[1]);
        if fmax <= 0.0 || mag <= 1e-6 * fmax {
            continue;
        }
        let pa = centre_of(*a, [0.0, 0.0]);
        let pb = centre_of(*b, pa);
        let pa = if matches!(a, Body::Grain(_)) {
            pa
        } else {
            centre_of(*a, pb)
        };
        c.line(pa, pb, "#c0392b", max_width_mm * mag / fmax);
    }
    // The caption's lines (split at '\n'), sized to fit the cell's width.
    let mut lines: Vec<String> = caption.lines().map(str::to_string).collect();
    lines.push(format!("line width: pair force (largest {fmax:.3} N/m)"));
    let longest = lines.iter().map(|l| l.chars().count()).max().unwrap_or(1) as f64;
    let size_mm = ((lx + 2.0 * r) * 1e3 / (0.6 * longest)).min(0.3 * r * 1e3);
    for (k, line) in lines.iter().enumerate() {
        c.text([-r, top_y + 1.6 * r - 1.4 * k as f64 * size_mm * 1e-3], size_mm, line);
    }
    c.finish()
}
