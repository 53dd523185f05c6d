//! A minimal SVG canvas in physical coordinates (metres, y up), drawn into a
//! page in millimetres with y down.

use std::fmt::Write;

use crate::geometry::Point;

/// An SVG drawing whose user coordinates are millimetres of the model.
pub struct SvgCanvas {
    min: Point,
    max: Point,
    body: String,
}

impl SvgCanvas {
    /// A canvas covering the box `[min, max]` (m) plus `margin_m` on each side.
    pub fn new(min: Point, max: Point, margin_m: f64) -> Self {
        SvgCanvas {
            min: [min[0] - margin_m, min[1] - margin_m],
            max: [max[0] + margin_m, max[1] + margin_m],
            body: String::new(),
        }
    }

    fn map(&self, p: Point) -> (f64, f64) {
        ((p[0] - self.min[0]) * 1e3, (self.max[1] - p[1]) * 1e3)
    }

    /// A closed path made of several rings, filled with the even-odd rule
    /// (so a void ring inside an outer ring is a hole).
    pub fn rings(&mut self, rings: &[&[Point]], fill: &str, stroke: &str, stroke_width_mm: f64) {
        let mut d = String::new();
        for ring in rings {
            for (k, &p) in ring.iter().enumerate() {
                let (x, y) = self.map(p);
                let _ = write!(d, "{}{x:.4} {y:.4} ", if k == 0 { 'M' } else { 'L' });
            }
            d.push_str("Z ");
        }
        let _ = writeln!(
            self.body,
            "<path d=\"{d}\" fill=\"{fill}\" fill-rule=\"evenodd\" stroke=\"{stroke}\" stroke-width=\"{stroke_width_mm}\"/>"
        );
    }

    /// Triangles as one path of thin outlines.
    pub fn triangles(&mut self, nodes: &[Point], tris: &[[usize; 3]], stroke: &str, stroke_width_mm: f64) {
        let mut d = String::new();
        for t in tris {
            for (k, &i) in t.iter().enumerate() {
                let (x, y) = self.map(nodes[i]);
                let _ = write!(d, "{}{x:.4} {y:.4} ", if k == 0 { 'M' } else { 'L' });
            }
            d.push_str("Z ");
        }
        let _ = writeln!(
            self.body,
            "<path d=\"{d}\" fill=\"none\" stroke=\"{stroke}\" stroke-width=\"{stroke_width_mm}\" stroke-linejoin=\"round\"/>"
        );
    }

    /// A circle of centre `c` and radius `r` (m).
    pub fn circle(&mut self, c: Point, r: f64, fill: &str, stroke: &str, stroke_width_mm: f64) {
        let (x, y) = self.map(c);
        let _ = writeln!(
            self.body,
            "<circle cx=\"{x:.4}\" cy=\"{y:.4}\" r=\"{:.4}\" fill=\"{fill}\" stroke=\"{stroke}\" stroke-width=\"{stroke_width_mm}\"/>",
            r * 1e3
        );
    }

    /// A straight line from `a` to `b` (m).
    pub fn line(&mut self, a: Point, b: Point, stroke: &str, stroke_width_mm: f64) {
        let (x1, y1) = self.map(a);
        let (x2, y2) = self.map(b);
        let _ = writeln!(
            self.body,
            "<line x1=\"{x1:.4}\" y1=\"{y1:.4}\" x2=\"{x2:.4}\" y2=\"{y2:.4}\" stroke=\"{stroke}\" stroke-width=\"{stroke_width_mm}\"/>"
        );
    }

    /// Text at `p` (m), `size_mm` high.
    pub fn text(&mut self, p: Point, size_mm: f64, text: &str) {
        let (x, y) = self.map(p);
        let esc = text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
        let _ = writeln!(
            self.body,
            "<text x=\"{x:.4}\" y=\"{y:.4}\" font-family=\"sans-serif\" font-size=\"{size_mm}\">{esc}</text>"
        );
    }

    /// The finished document, displayed at most 200 mm wide (and at most ten
    /// times life size).
    pub fn finish(self) -> String {
        let w = (self.max[0] - self.min[0]) * 1e3;
        let h = (self.max[1] - self.min[1]) * 1e3;
        let scale = (200.0 / w.max(1e-9)).min(10.0);
        format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{:.1}mm\" height=\"{:.1}mm\" viewBox=\"0 0 {w:.4} {h:.4}\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n{}</svg>\n",
            w * scale,
            h * scale,
            self.body
        )
    }
}
