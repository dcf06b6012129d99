//! `gpr_grid`: the GP mean of one target over a 2-D grid of two features,
//! the others held at their data mean (seed Fig. 12: θ_roll(k+1) over
//! (θ_roll(k), u(k))). Grid ranges are the data ranges of the two features.

use anyhow::Context;

use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::rl::model::{load_model, TransitionModel};

crate::stage_params! {
    pub struct GprGridParams {
        /// Feature on the grid's first axis.
        x: String = "roll_rad".to_string(), unit "";
        /// Feature on the grid's second axis.
        y: String = "u_rad".to_string(), unit "";
        /// Target whose predictive mean is tabulated.
        target: String = "next_roll_rad".to_string(), unit "";
        /// Grid points per axis.
        grid: usize = 41, unit "points";
    }
}

pub struct GprGrid;

/// The grid as columns (x, y, mean, std), x slowest.
pub(crate) fn grid_values(
    model: &dyn TransitionModel,
    p: &GprGridParams,
    means: &[f64],
    ranges: [(f64, f64); 2],
) -> anyhow::Result<[Vec<f64>; 4]> {
    let f = model.features();
    let pos = |name: &str| {
        f.iter()
            .position(|x| x == name)
            .with_context(|| format!("feature `{name}` is not a model feature ({})", f.join(", ")))
    };
    let (ix, iy) = (pos(&p.x)?, pos(&p.y)?);
    let it = model
        .targets()
        .iter()
        .position(|t| *t == p.target)
        .with_context(|| format!("target `{}` is not a model target ({})", p.target, model.targets().join(", ")))?;
    let n = p.grid.max(2);
    let at = |(lo, hi): (f64, f64), i: usize| lo + (hi - lo) * i as f64 / (n - 1) as f64;
    let mut out: [Vec<f64>; 4] = Default::default();
    for i in 0..n {
        for j in 0..n {
            let mut z = means.to_vec();
            z[ix] = at(ranges[0], i);
            z[iy] = at(ranges[1], j);
            let (m, v) = model.predict(&z)[it];
            out[0].push(z[ix]);
            out[1].push(z[iy]);
            out[2].push(m);
            out[3].push(v.max(0.0).sqrt());
        }
    }
    Ok(out)
}

impl Stage for GprGrid {
    const KIND: &'static str = "gpr_grid";
    const VERSION: u32 = 1;
    const DOC: &'static str =
        "GP predictive mean of a target over a 2-D feature grid (seed Fig. 12), other features at their data mean";
    type Params = GprGridParams;
    fn inputs() -> Vec<InputDecl> {
        vec![
            InputDecl::one("model", "GP JSON from gpr_train"),
            InputDecl::one("data", "the table the GP was trained on (ranges and means)"),
        ]
    }
    fn outputs(_: &GprGridParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset("grid", "grid.parquet", "columns <x>, <y>, mean, std (std includes the noise term)")]
    }
    fn check(p: &GprGridParams) -> Result<(), super::params::ParamError> {
        if p.grid < 2 {
            return Err(super::params::ParamError {
                key: Some("grid".into()),
                message: format!("grid must be at least 2, got {}", p.grid),
            });
        }
        if p.x == p.y {
            return Err(super::params::ParamError {
                key: Some("y".into()),
                message: format!("x and y must differ, both are `{}`", p.x),
            });
        }
        Ok(())
    }
    fn run(p: &GprGridParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let model = load_model(ctx.input("model")?)?;
        let path = ctx.input("data")?;
        let df = data::read_table(path)?;
        let mut means = Vec::new();
        let mut ranges = [(0.0, 0.0); 2];
        for f in model.features() {
            let col = data::column_f64(&df, f, path)?;
            means.push(col.iter().sum::<f64>() / col.len().max(1) as f64);
            let r = col.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(*v), h.max(*v)));
            if *f == p.x {
                ranges[0] = r;
            }
            if *f == p.y {
                ranges[1] = r;
            }
        }
        let [x, y, m, s] = grid_values(model.as_ref(), p, &means, ranges)?;
        let (mmin, mmax) = m.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(*v), h.max(*v)));
        let t = Table::new().f64(&p.x, "", x).f64(&p.y, "", y).f64("mean", "", m).f64("std", "", s);
        data::write_parquet(ctx.output("grid")?, &t, &ctx.file_meta()).context("writing the grid table")?;
        Ok(Metrics::from([("mean_min".into(), mmin), ("mean_max".into(), mmax)]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::model::LinearGaussian;

    #[test]
    fn grid_of_a_linear_model_is_the_plane() {
        let m = LinearGaussian {
            features: vec!["roll_rad".into(), "phase_rad".into(), "u_rad".into()],
            targets: vec!["next_roll_rad".into()],
            a: vec![vec![0.5, 2.0, -1.0]],
            c: vec![0.1],
            noise_var: vec![0.04],
        };
        let p = GprGridParams { x: "roll_rad".into(), y: "u_rad".into(), target: "next_roll_rad".into(), grid: 3 };
        let [x, y, mean, std] = grid_values(&m, &p, &[0.0, 0.25, 0.0], [(-1.0, 1.0), (0.0, 0.2)]).unwrap();
        assert_eq!(x.len(), 9);
        for i in 0..9 {
            let want = 0.5 * x[i] + 2.0 * 0.25 - y[i] + 0.1;
            assert!((mean[i] - want).abs() < 1e-12);
            assert!((std[i] - 0.2).abs() < 1e-12);
        }
        assert_eq!((x[0], y[0], x[8], y[8]), (-1.0, 0.0, 1.0, 0.2));
    }
}
