//! Broad phase: pairs of bodies whose bounding circles come within a margin,
//! found with a uniform grid over the body centres (never all against all).

use std::collections::HashMap;

use crate::geometry::Point;

/// A body's bounding circle.
#[derive(Debug, Clone, Copy)]
pub struct BodyBox {
    /// Centre (m).
    pub centre: Point,
    /// Radius (m).
    pub radius_m: f64,
}

/// Index pairs `(i, j)`, `i < j`, of bodies whose bounding circles are closer
/// than `margin_m`, in increasing order. The grid's cell is the largest
/// diameter plus the margin, so only neighbouring cells need testing.
pub fn candidate_pairs(bodies: &[BodyBox], margin_m: f64) -> Vec<(usize, usize)> {
    let rmax = bodies.iter().map(|b| b.radius_m).fold(0.0, f64::max);
    let cell = 2.0 * rmax + margin_m;
    let key = |p: Point| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, b) in bodies.iter().enumerate() {
        grid.entry(key(b.centre)).or_default().push(i);
    }
    let mut pairs = Vec::new();
    for (i, b) in bodies.iter().enumerate() {
        let (cx, cy) = key(b.centre);
        for dx in -1..=1 {
            for dy in -1..=1 {
                if let Some(list) = grid.get(&(cx + dx, cy + dy)) {
                    for &j in list {
                        if j > i {
                            let o = bodies[j];
                            let d = (o.centre[0] - b.centre[0]).hypot(o.centre[1] - b.centre[1]);
                            if d < b.radius_m + o.radius_m + margin_m {
                                pairs.push((i, j));
                            }
                        }
                    }
                }
            }
        }
    }
    pairs.sort_unstable();
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_exactly_the_close_pairs() {
        let bodies: Vec<BodyBox> = (0..30)
            .map(|i| BodyBox {
                centre: [(i % 6) as f64 * 2.0, (i / 6) as f64 * 2.0],
                radius_m: 1.0,
            })
            .collect();
        let pairs = candidate_pairs(&bodies, 0.1);
        let mut brute = Vec::new();
        for i in 0..30 {
            for j in i + 1..30 {
                let (a, b) = (bodies[i].centre, bodies[j].centre);
                if (a[0] - b[0]).hypot(a[1] - b[1]) < 2.1 {
                    brute.push((i, j));
                }
            }
        }
        assert_eq!(pairs, brute);
        assert_eq!(pairs.len(), 5 * 5 + 6 * 4);
    }
}
