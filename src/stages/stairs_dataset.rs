//! Stage `stairs_dataset`: the labelled extended states of seed §4.
//!
//! Stances × distances × heights extended states, each simulated with every
//! controller (definitions of stance, extended state and success in
//! [`crate::sim::biped::dataset`]). Rows are split into `shards` contiguous
//! blocks written hive-style (`data/shard=K/part-0.parquet`); shard K is a
//! function of (base seed, K) alone: the stance pool is a deterministic
//! function of the base seed and every trial runs from its own state on one
//! thread, so the output does not depend on the thread count.

use std::sync::Arc;

use anyhow::Context;
use rayon::prelude::*;

use super::params::ParamError;
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::sim::biped::dataset::{self as ds, DatasetConfig, Reference, Stance, TrialResult, FEATURE_NAMES};
use crate::sim::biped::GaitSet;

crate::stage_params! {
    pub struct StairsParams {
        /// Stances at right-foot touchdown (normal execution of each controller and the first steps after switches).
        stances: usize = 40, unit "stances";
        /// Stair distances per stance, evenly spaced in [distance_min_m, distance_max_m].
        distances: usize = 20, unit "values";
        /// Stair heights per stance, evenly spaced in [height_min_m, height_max_m].
        heights: usize = 10, unit "values";
        /// Smallest distance δ from the stance (right) toe to the stair edge.
        distance_min_m: f64 = 0.10, unit "m";
        /// Largest distance δ.
        distance_max_m: f64 = 2.5, unit "m";
        /// Lowest stair.
        height_min_m: f64 = 0.03, unit "m";
        /// Highest stair.
        height_max_m: f64 = 0.30, unit "m";
        /// Simulated time per trial before it counts as a timeout (failure).
        horizon_s: f64 = 5.0, unit "s";
        /// Physics step (the gaits were tuned at 0.001 s).
        dt_s: f64 = 0.001, unit "s";
        /// Normal execution before stances and stable-gait states are sampled.
        warmup_s: f64 = 10.0, unit "s";
        /// Window of normal execution sampled after the warm-up.
        sample_s: f64 = 10.0, unit "s";
        /// Right touchdowns after a switch kept as stances.
        switch_steps: usize = 3, unit "steps";
        /// The hip must pass the stair edge by this much to count as climbed.
        climb_margin_m: f64 = 0.3, unit "m";
        /// Largest L2 distance of a touchdown's 17-number gait descriptor to the controller's stable-gait set that counts as stable.
        stable_threshold: f64 = 3.0, unit "mixed (rad, rad/s, m, m/s)";
        /// Number of hive partitions (shard=K) of the output.
        shards: usize = 8, unit "shards";
    }
}

impl StairsParams {
    pub fn config(&self) -> DatasetConfig {
        DatasetConfig {
            stances: self.stances,
            distances: self.distances,
            heights: self.heights,
            distance_min_m: self.distance_min_m,
            distance_max_m: self.distance_max_m,
            height_min_m: self.height_min_m,
            height_max_m: self.height_max_m,
            horizon_s: self.horizon_s,
            warmup_s: self.warmup_s,
            sample_s: self.sample_s,
            switch_steps: self.switch_steps,
            climb_margin_m: self.climb_margin_m,
            stable_threshold: self.stable_threshold,
            dt_s: self.dt_s,
        }
    }
}

pub struct StairsDataset;

/// The seed label of the stance pool.
pub const STANCE_STREAM: &str = "stairs_dataset/stances";

/// Everything shards share, computed from the base seed.
pub struct Prepared {
    pub gaits: Arc<GaitSet>,
    pub cfg: DatasetConfig,
    pub reference: Reference,
    pub stances: Vec<Stance>,
}

impl Prepared {
    pub fn new(p: &StairsParams, base_seed: u64) -> Prepared {
        let gaits = Arc::new(GaitSet::builtin());
        let cfg = p.config();
        let sources = ds::sample_sources(&gaits, &cfg);
        let reference = Reference::from_normal(&sources.normal);
        let stances = ds::pick_stances(sources.pools, &cfg, crate::seed::derive_seed(base_seed, STANCE_STREAM));
        Prepared { gaits, cfg, reference, stances }
    }

    /// Rows of shard `k` of `shards` (contiguous blocks).
    pub fn shard_rows(&self, k: usize, shards: usize) -> std::ops::Range<usize> {
        let n = self.stances.len() * self.cfg.distances * self.cfg.heights;
        (k * n / shards)..((k + 1) * n / shards)
    }

    /// Simulates one shard (every row × every controller), in row order.
    pub fn shard(&self, k: usize, shards: usize, on_episode: &(dyn Fn() + Sync)) -> (Table, Vec<Vec<TrialResult>>) {
        let rows: Vec<usize> = self.shard_rows(k, shards).collect();
        let dist = self.cfg.distance_grid();
        let hgt = self.cfg.height_grid();
        let (nd, nh) = (self.cfg.distances, self.cfg.heights);
        let ng = self.gaits.gaits.len();
        let jobs: Vec<(usize, usize)> = rows.iter().flat_map(|&r| (0..ng).map(move |g| (r, g))).collect();
        let results: Vec<TrialResult> = jobs
            .par_iter()
            .map(|&(r, g)| {
                let (s, i, j) = (r / (nd * nh), (r / nh) % nd, r % nh);
                let out =
                    ds::stair_trial(&self.gaits, &self.reference, &self.cfg, &self.stances[s].body, dist[i], hgt[j], g);
                on_episode();
                out
            })
            .collect();
        let per_row: Vec<Vec<TrialResult>> = results.chunks(ng).map(|c| c.to_vec()).collect();

        let mut feats: Vec<Vec<f64>> = vec![Vec::with_capacity(rows.len()); FEATURE_NAMES.len()];
        let mut meta = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for &r in &rows {
            let (s, i, j) = (r / (nd * nh), (r / nh) % nd, r % nh);
            let st = &self.stances[s];
            let x = ds::extended_state(&st.body, 0.0, dist[i], hgt[j]);
            for (c, v) in x.iter().enumerate() {
                feats[c].push(*v);
            }
            meta.0.push(r as i64);
            meta.1.push(s as i64);
            meta.2.push(st.source.clone());
            meta.3.push(st.steps_after_switch as i64);
            meta.4.push(i as i64);
            meta.5.push(j as i64);
        }
        let mut t = Table::new()
            .i64("meta_row", "", meta.0)
            .i64("meta_stance", "", meta.1)
            .str("meta_source", meta.2)
            .i64("meta_steps_after_switch", "steps", meta.3)
            .i64("meta_distance_index", "", meta.4)
            .i64("meta_height_index", "", meta.5)
            .i64("meta_shard", "", vec![k as i64; rows.len()]);
        for (c, name) in FEATURE_NAMES.iter().enumerate() {
            t = t.f64(name, feature_unit(name), std::mem::take(&mut feats[c]));
        }
        for (g, gait) in self.gaits.gaits.iter().enumerate() {
            let n = &gait.name;
            t = t.bool(&format!("success_{n}"), per_row.iter().map(|r| r[g].reason == ds::Reason::Success).collect());
        }
        for (g, gait) in self.gaits.gaits.iter().enumerate() {
            let n = &gait.name;
            t = t
                .str(&format!("outcome_{n}_reason"), per_row.iter().map(|r| r[g].reason.as_str().to_string()).collect())
                .f64(&format!("outcome_{n}_time_s"), "s", per_row.iter().map(|r| r[g].time_s).collect())
                .f64(&format!("outcome_{n}_distance_m"), "m", per_row.iter().map(|r| r[g].distance_m).collect())
                .bool(&format!("outcome_{n}_climbed"), per_row.iter().map(|r| r[g].climbed).collect())
                .f64(
                    &format!("outcome_{n}_stable_distance"),
                    "mixed",
                    per_row
                        .iter()
                        .map(|r| if r[g].stable_distance.is_finite() { r[g].stable_distance } else { f64::NAN })
                        .collect(),
                );
        }
        (t, per_row)
    }
}

/// The unit of a feature column, from its suffix.
pub fn feature_unit(name: &str) -> &'static str {
    if name.ends_with("_rad") {
        "rad"
    } else if name.ends_with("_radps") {
        "rad/s"
    } else if name.ends_with("_mps") {
        "m/s"
    } else {
        "m"
    }
}

impl Stage for StairsDataset {
    const KIND: &'static str = "stairs_dataset";
    const VERSION: u32 = 2;
    const DOC: &'static str =
        "Bip7 stair dataset (seed §4): extended states at right touchdown, labelled per controller (climbed and stable)";
    type Params = StairsParams;
    fn inputs() -> Vec<InputDecl> {
        vec![]
    }
    fn outputs(_: &StairsParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset(
            "data",
            "data/",
            "hive-partitioned table: meta_*, 19 features, success_<controller>, outcome_<controller>_*",
        )]
    }
    fn check(p: &StairsParams) -> Result<(), ParamError> {
        let bad = |key: &str, message: String| Err(ParamError { key: Some(key.to_string()), message });
        if p.stances == 0 || p.distances == 0 || p.heights == 0 {
            return bad("stances", "stances, distances and heights must be at least 1".into());
        }
        if p.shards == 0 {
            return bad("shards", "shards must be at least 1".into());
        }
        if !(p.distance_min_m > 0.0 && p.distance_min_m <= p.distance_max_m) {
            return bad(
                "distance_min_m",
                format!(
                    "expected 0 < distance_min_m <= distance_max_m, got {} and {}",
                    p.distance_min_m, p.distance_max_m
                ),
            );
        }
        if !(p.height_min_m >= 0.0 && p.height_min_m <= p.height_max_m) {
            return bad(
                "height_min_m",
                format!("expected 0 <= height_min_m <= height_max_m, got {} and {}", p.height_min_m, p.height_max_m),
            );
        }
        if !(p.horizon_s > 0.0) {
            return bad("horizon_s", format!("expected a positive horizon, got {}", p.horizon_s));
        }
        if !(p.dt_s > 0.0 && p.dt_s <= 0.002) {
            return bad(
                "dt_s",
                format!("expected 0 < dt_s <= 0.002 s (the PD loop is unstable beyond), got {}", p.dt_s),
            );
        }
        Ok(())
    }
    fn run(p: &StairsParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let wall = std::time::Instant::now();
        let prep = Prepared::new(p, ctx.seed);
        anyhow::ensure!(
            prep.stances.len() == p.stances,
            "stairs_dataset: only {} stances could be sampled, `stances` = {} asked (raise `sample_s` or lower `stances`)",
            prep.stances.len(),
            p.stances
        );
        let shards = p.shards.min(p.config().rows()).max(1);
        let pb = ctx.progress((prep.cfg.rows() * prep.gaits.gaits.len()) as u64, "episodes");
        let inc = || pb.inc(1);
        let mut tables = Vec::with_capacity(shards);
        let mut all = Vec::new();
        for k in 0..shards {
            let (t, r) = prep.shard(k, shards, &inc);
            tables.push(t);
            all.extend(r);
        }
        pb.finish_and_clear();
        data::write_shards(ctx.output("data")?, &tables, &ctx.file_meta()).context("writing the stair dataset")?;

        let rows = all.len();
        let sim: f64 = all.iter().flat_map(|r| r.iter()).map(|r| r.time_s).sum();
        let mut m = Metrics::new();
        m.insert("rows".into(), rows as f64);
        m.insert("episodes".into(), (rows * prep.gaits.gaits.len()) as f64);
        m.insert("sim_seconds".into(), sim);
        for (g, gait) in prep.gaits.gaits.iter().enumerate() {
            let ok = all.iter().filter(|r| r[g].reason == ds::Reason::Success).count();
            let falls = all.iter().filter(|r| r[g].reason == ds::Reason::Fall).count();
            m.insert(format!("success_rate_{}", gait.name), ok as f64 / rows.max(1) as f64);
            m.insert(format!("fall_rate_{}", gait.name), falls as f64 / rows.max(1) as f64);
        }
        let secs = wall.elapsed().as_secs_f64();
        m.insert("wall_seconds".into(), secs);
        m.insert("sim_seconds_per_wall_second".into(), sim / secs.max(1e-9));
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::params::{Params, RawParams};

    fn params(kv: &[(&str, toml::Value)]) -> Result<StairsParams, ParamError> {
        let mut raw = RawParams::new();
        for (k, v) in kv {
            raw.insert(k.to_string(), v.clone());
        }
        let p = StairsParams::from_raw(&raw)?;
        StairsDataset::check(&p)?;
        Ok(p)
    }

    #[test]
    fn defaults_are_paper_scale() {
        let p = params(&[]).unwrap();
        assert_eq!(p.config().rows(), 8000);
        assert_eq!((p.horizon_s, p.dt_s), (5.0, 0.001));
    }

    #[test]
    fn bad_params_name_the_parameter() {
        let e = params(&[("distance_min_m", toml::Value::Float(3.0))]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("distance_min_m"));
        assert!(e.message.contains("3") && e.message.contains("2.5"), "{}", e.message);
        let e = params(&[("dt_s", toml::Value::Float(0.01))]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("dt_s"));
        let e = params(&[("shards", toml::Value::Integer(0))]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("shards"));
        let e = params(&[("stance", toml::Value::Integer(3))]).unwrap_err();
        assert!(e.message.contains("stances"), "{}", e.message);
    }

    #[test]
    fn feature_units_follow_the_suffix() {
        let units: Vec<&str> = FEATURE_NAMES.iter().map(|n| feature_unit(n)).collect();
        assert_eq!(units[0], "rad");
        assert_eq!(units[7], "rad/s");
        assert_eq!(&units[14..], &["m", "m/s", "m/s", "m", "m"]);
    }
}
