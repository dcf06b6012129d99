//! Terrain: flat ground with step-ups (stairs). A stair at `x` of height `h`
//! raises the ground by `h` for every point past `x`; heights accumulate, so
//! a course is a staircase of levels separated by flat runs.

use serde::{Deserialize, Serialize};

/// A step-up: the ground rises by `h` metres at `x`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stair {
    /// Position of the stair's edge (riser) (m).
    pub x: f64,
    /// Height of the riser (m).
    pub h: f64,
}

/// Flat ground at y = 0 plus stairs, sorted by `x`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Terrain {
    pub stairs: Vec<Stair>,
}

/// How far the ground extends behind x = 0 and past the last stair (m).
pub const GROUND_BEFORE: f64 = 20.0;
pub const GROUND_AFTER: f64 = 200.0;

impl Terrain {
    pub fn flat() -> Terrain {
        Terrain { stairs: Vec::new() }
    }

    /// A single step-up at `x` of height `h` (the dataset's "next stair").
    pub fn single(x: f64, h: f64) -> Terrain {
        Terrain { stairs: vec![Stair { x, h }] }
    }

    /// Stairs given in any order; kept sorted by position.
    pub fn with_stairs(mut stairs: Vec<Stair>) -> Terrain {
        stairs.sort_by(|a, b| a.x.total_cmp(&b.x));
        Terrain { stairs }
    }

    /// Ground height at `x` (m).
    pub fn height_at(&self, x: f64) -> f64 {
        self.stairs.iter().take_while(|s| s.x <= x).map(|s| s.h).sum()
    }

    /// Index of the first stair whose edge lies strictly ahead of `x`.
    pub fn next_stair(&self, x: f64) -> Option<usize> {
        self.stairs.iter().position(|s| s.x > x)
    }

    /// Number of stairs whose edge lies behind `x`.
    pub fn stairs_behind(&self, x: f64) -> usize {
        self.stairs.iter().take_while(|s| s.x <= x).count()
    }

    /// Axis-aligned boxes (x0, x1, top y) that make up the ground: one per level.
    pub fn boxes(&self) -> Vec<(f64, f64, f64)> {
        let end = self.stairs.last().map_or(0.0, |s| s.x) + GROUND_AFTER;
        let mut out = Vec::with_capacity(self.stairs.len() + 1);
        let mut x0 = -GROUND_BEFORE;
        let mut y = 0.0;
        for s in &self.stairs {
            out.push((x0, s.x, y));
            x0 = s.x;
            y += s.h;
        }
        out.push((x0, end, y));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heights_accumulate_along_a_course() {
        let t = Terrain::with_stairs(vec![Stair { x: 3.0, h: 0.2 }, Stair { x: 1.0, h: 0.1 }]);
        assert_eq!(t.height_at(0.5), 0.0);
        assert_eq!(t.height_at(1.5), 0.1);
        assert!((t.height_at(3.5) - 0.3).abs() < 1e-12);
        assert_eq!(t.next_stair(0.0), Some(0));
        assert_eq!(t.next_stair(2.0), Some(1));
        assert_eq!(t.next_stair(4.0), None);
        assert_eq!(t.stairs_behind(3.5), 2);
        let b = t.boxes();
        assert_eq!(b.len(), 3);
        assert_eq!((b[1].0, b[1].1, b[1].2), (1.0, 3.0, 0.1));
    }
}
