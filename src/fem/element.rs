//! Element matrices of 2D small-strain elasticity on linear and quadratic
//! (isoparametric) triangles: stiffness `K_e = int B^T D B`, consistent mass
//! `M_e = rho int N^T N`, and stresses `sigma = D B u_e`.
//!
//! Element DOFs are interleaved like the global ones. Linear elements use
//! the degree-2 rule (exact for their mass and stiffness); quadratic ones the
//! degree-4 rule (exact for straight sides; curved boundary elements, whose
//! Jacobian varies, are integrated to the rule's accuracy).

use super::material::Material;
use super::quadrature::{TriangleRule, TRI_DEGREE_2, TRI_DEGREE_4};
use super::space::ElementOrder;
use crate::error::{Error, Result};
use crate::geometry::Point;

/// Largest number of element DOFs (quadratic: 12).
pub const MAX_ELEMENT_DOFS: usize = 12;

/// Shape functions and their derivatives with respect to the reference
/// coordinates `(xi, eta) = (L2, L3)`, at barycentric point `l`.
pub fn shape(order: ElementOrder, l: [f64; 3]) -> ([f64; 6], [[f64; 2]; 6]) {
    let [l1, l2, l3] = l;
    match order {
        ElementOrder::Linear => (
            [l1, l2, l3, 0.0, 0.0, 0.0],
            [[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0], [0.0; 2], [0.0; 2], [0.0; 2]],
        ),
        ElementOrder::Quadratic => (
            [
                l1 * (2.0 * l1 - 1.0),
                l2 * (2.0 * l2 - 1.0),
                l3 * (2.0 * l3 - 1.0),
                4.0 * l1 * l2,
                4.0 * l2 * l3,
                4.0 * l3 * l1,
            ],
            [
                [1.0 - 4.0 * l1, 1.0 - 4.0 * l1],
                [4.0 * l2 - 1.0, 0.0],
                [0.0, 4.0 * l3 - 1.0],
                [4.0 * (l1 - l2), -4.0 * l2],
                [4.0 * l3, 4.0 * l2],
                [-4.0 * l3, 4.0 * (l1 - l3)],
            ],
        ),
    }
}

/// The rule used for an element order.
pub fn rule(order: ElementOrder) -> &'static TriangleRule {
    match order {
        ElementOrder::Linear => &TRI_DEGREE_2,
        ElementOrder::Quadratic => &TRI_DEGREE_4,
    }
}

/// Physical shape-function gradients at barycentric point `l` and the
/// Jacobian determinant of the map (twice the local area scale). Errors when
/// the element is inverted or degenerate there.
pub fn gradients(order: ElementOrder, x: &[Point], l: [f64; 3]) -> Result<([f64; 6], [[f64; 2]; 6], f64)> {
    let (n, dn) = shape(order, l);
    let k = order.nodes_per_element();
    let (mut a, mut b, mut c, mut d) = (0.0, 0.0, 0.0, 0.0);
    for i in 0..k {
        a += x[i][0] * dn[i][0];
        b += x[i][0] * dn[i][1];
        c += x[i][1] * dn[i][0];
        d += x[i][1] * dn[i][1];
    }
    let det = a * d - b * c;
    if det.is_nan() || det <= 0.0 {
        return Err(Error::Numerical(format!(
            "element inverted or degenerate (Jacobian determinant {det:e})"
        )));
    }
    let mut g = [[0.0; 2]; 6];
    for i in 0..k {
        g[i] = [
            (dn[i][0] * d - dn[i][1] * c) / det,
            (-dn[i][0] * b + dn[i][1] * a) / det,
        ];
    }
    Ok((n, g, det))
}

/// Element stiffness and consistent mass, row-major `ndof x ndof` into `ke`
/// and `me` (`ndof = 2 * nodes_per_element`).
pub fn element_matrices(
    order: ElementOrder,
    x: &[Point],
    mat: &Material,
    ke: &mut [f64],
    me: &mut [f64],
) -> Result<()> {
    let k = order.nodes_per_element();
    let nd = 2 * k;
    ke[..nd * nd].fill(0.0);
    me[..nd * nd].fill(0.0);
    let dm = mat.d_matrix();
    let r = rule(order);
    for (l, w) in r.points.iter().zip(r.weights) {
        let (n, g, det) = gradients(order, x, *l)?;
        let jw = 0.5 * det * w; // reference triangle area 1/2
        for i in 0..k {
            // B_i columns (x, y) in Voigt rows (xx, yy, xy).
            let bi = [[g[i][0], 0.0], [0.0, g[i][1]], [g[i][1], g[i][0]]];
            for j in 0..k {
                let bj = [[g[j][0], 0.0], [0.0, g[j][1]], [g[j][1], g[j][0]]];
                for (p, q) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    let mut s = 0.0;
                    for (row_a, bi_a) in bi.iter().enumerate() {
                        for (row_b, bj_b) in bj.iter().enumerate() {
                            s += bi_a[p] * dm[row_a][row_b] * bj_b[q];
                        }
                    }
                    ke[(2 * i + p) * nd + 2 * j + q] += jw * s;
                }
                let m = jw * mat.density_kg_m3 * n[i] * n[j];
                me[(2 * i) * nd + 2 * j] += m;
                me[(2 * i + 1) * nd + 2 * j + 1] += m;
            }
        }
    }
    Ok(())
}

/// Area of an element by the rule (exact for the isoparametric map's area,
/// whose Jacobian is at most quadratic).
pub fn element_area(order: ElementOrder, x: &[Point]) -> Result<f64> {
    let r = rule(order);
    let mut a = 0.0;
    for (l, w) in r.points.iter().zip(r.weights) {
        a += 0.5 * w * gradients(order, x, *l)?.2;
    }
    Ok(a)
}

/// Small strain `(eps_xx, eps_yy, gamma_xy)` at barycentric point `l` of an
/// element with node coordinates `x` and nodal displacements `u` (interleaved).
pub fn strain_at(order: ElementOrder, x: &[Point], u: &[f64], l: [f64; 3]) -> Result<[f64; 3]> {
    let (_, g, _) = gradients(order, x, l)?;
    let mut e = [0.0; 3];
    for i in 0..order.nodes_per_element() {
        e[0] += g[i][0] * u[2 * i];
        e[1] += g[i][1] * u[2 * i + 1];
        e[2] += g[i][1] * u[2 * i] + g[i][0] * u[2 * i + 1];
    }
    Ok(e)
}

/// In-plane stress `(sigma_xx, sigma_yy, sigma_xy)` (Pa) from a strain.
pub fn stress_from_strain(mat: &Material, e: [f64; 3]) -> [f64; 3] {
    let d = mat.d_matrix();
    [
        d[0][0] * e[0] + d[0][1] * e[1],
        d[1][0] * e[0] + d[1][1] * e[1],
        d[2][2] * e[2],
    ]
}

/// The physical point of barycentric point `l`.
pub fn map_point(order: ElementOrder, x: &[Point], l: [f64; 3]) -> Point {
    let (n, _) = shape(order, l);
    let mut p = [0.0; 2];
    for i in 0..order.nodes_per_element() {
        p[0] += n[i] * x[i][0];
        p[1] += n[i] * x[i][1];
    }
    p
}
