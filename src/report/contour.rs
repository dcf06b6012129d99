//! Marching squares: the level set z = c of a function sampled on a
//! rectangular grid, as line segments (linear interpolation along cell
//! edges). Used for the classifiers' decision boundary p = 0.5 over
//! (stair distance, stair height). Squares with a missing corner are
//! skipped; saddles are resolved by the mean of the four corners.

/// A line segment ((x0, y0), (x1, y1)).
pub type Segment = ((f64, f64), (f64, f64));

/// Segments of the level `c` of `z[i][j]` sampled at (`xs[i]`, `ys[j]`).
pub fn level_segments(xs: &[f64], ys: &[f64], z: &[Vec<Option<f64>>], c: f64) -> Vec<Segment> {
    let mut out = Vec::new();
    if xs.len() < 2 || ys.len() < 2 {
        return out;
    }
    for i in 0..xs.len() - 1 {
        for j in 0..ys.len() - 1 {
            let get = |a: usize, b: usize| z.get(a).and_then(|r| r.get(b)).copied().flatten();
            let (Some(z00), Some(z10), Some(z11), Some(z01)) =
                (get(i, j), get(i + 1, j), get(i + 1, j + 1), get(i, j + 1))
            else {
                continue;
            };
            let (x0, x1, y0, y1) = (xs[i], xs[i + 1], ys[j], ys[j + 1]);
            // corners counter-clockwise: 0 = (x0,y0), 1 = (x1,y0), 2 = (x1,y1), 3 = (x0,y1)
            let corners = [(x0, y0, z00), (x1, y0, z10), (x1, y1, z11), (x0, y1, z01)];
            let above: Vec<bool> = corners.iter().map(|c3| c3.2 >= c).collect();
            // crossing point on edge e (from corner e to corner e+1)
            let cross = |e: usize| {
                let (xa, ya, za) = corners[e];
                let (xb, yb, zb) = corners[(e + 1) % 4];
                let t = if (zb - za).abs() > 0.0 { ((c - za) / (zb - za)).clamp(0.0, 1.0) } else { 0.5 };
                (xa + t * (xb - xa), ya + t * (yb - ya))
            };
            let edges: Vec<usize> = (0..4).filter(|&e| above[e] != above[(e + 1) % 4]).collect();
            match edges.len() {
                2 => out.push((cross(edges[0]), cross(edges[1]))),
                4 => {
                    let centre_above = (z00 + z10 + z11 + z01) / 4.0 >= c;
                    // the corners that share the centre's side are joined through the middle
                    if centre_above == above[0] {
                        out.push((cross(0), cross(1)));
                        out.push((cross(2), cross(3)));
                    } else {
                        out.push((cross(3), cross(0)));
                        out.push((cross(1), cross(2)));
                    }
                }
                _ => {}
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, lo: f64, hi: f64) -> Vec<f64> {
        (0..n).map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64).collect()
    }

    #[test]
    fn a_plane_gives_the_exact_straight_line() {
        // z = x: the level 0.3 is the line x = 0.3, exactly under linear interpolation
        let xs = grid(11, 0.0, 1.0);
        let ys = grid(6, 0.0, 1.0);
        let z: Vec<Vec<Option<f64>>> = xs.iter().map(|&x| ys.iter().map(|_| Some(x)).collect()).collect();
        let s = level_segments(&xs, &ys, &z, 0.3);
        assert_eq!(s.len(), ys.len() - 1);
        for ((xa, _), (xb, _)) in &s {
            assert!((xa - 0.3).abs() < 1e-12 && (xb - 0.3).abs() < 1e-12);
        }
        let total: f64 = s.iter().map(|((_, ya), (_, yb))| (yb - ya).abs()).sum();
        assert!((total - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_circle_is_traced_within_the_interpolation_error() {
        // z = x² + y², level r² = 0.25: endpoints lie on the circle up to O(h²)
        let xs = grid(41, -1.0, 1.0);
        let z: Vec<Vec<Option<f64>>> = xs.iter().map(|&x| xs.iter().map(|&y| Some(x * x + y * y)).collect()).collect();
        let s = level_segments(&xs, &xs, &z, 0.25);
        assert!(s.len() > 20);
        let h = 0.05;
        for (a, b) in &s {
            for (x, y) in [a, b] {
                assert!(((x * x + y * y).sqrt() - 0.5).abs() < h * h, "({x}, {y})");
            }
        }
        // the length approaches the circumference π
        let len: f64 = s.iter().map(|(a, b)| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()).sum();
        assert!((len - std::f64::consts::PI).abs() < 0.02, "{len}");
    }

    #[test]
    fn missing_cells_and_constant_fields_give_nothing() {
        let xs = grid(3, 0.0, 1.0);
        let z = vec![vec![Some(0.0), None, Some(1.0)]; 3];
        // every square has a missing corner
        assert!(level_segments(&xs, &xs, &z, 0.5).is_empty());
        let flat = vec![vec![Some(1.0); 3]; 3];
        assert!(level_segments(&xs, &xs, &flat, 0.5).is_empty());
    }

    #[test]
    fn saddle_gives_two_segments() {
        let xs = [0.0, 1.0];
        let z = vec![vec![Some(1.0), Some(0.0)], vec![Some(0.0), Some(1.0)]];
        assert_eq!(level_segments(&xs, &xs, &z, 0.5).len(), 2);
    }
}
