//! Stage `stairs_dataset`: the labelled extended states of seed §4.
//!
//! Stances × distances × heights extended states, each simulated with every
//! controller of the gait file (input `gaits`: any number of controllers,
//! one `success_<name>` label each; definitions of stance, extended state and success in
//! [`crate::sim::biped::dataset`]). Rows are split into `shards` contiguous
//! blocks written hive-style (`data/shard=K/part-0.parquet`); shard K is a
//! function of (base seed, K) alone: the stance pool is a deterministic
//! function of the base seed and every trial runs from its own state on one
//! thread, so the output does not depend on the thread count.

use std::sync::Arc;

use anyhow::Context;
use rayon::prelude::*;

use super::params::ParamError;
use super::{InputDecl, Metrics, OutputDecl, Resources, ShardPart, Stage, StageCtx};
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
    pub fn new(p: &StairsParams, base_seed: u64, gaits: Arc<GaitSet>) -> Prepared {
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
        let (t, per_row, _) = self.shard_stepped(k, shards, on_episode);
        (t, per_row)
    }

    /// [`Prepared::shard`], and the simulated seconds actually stepped: the
    /// rows of one stance and distance (heights, consecutive in row order)
    /// share the run up to the stair (`ds::stair_trials`), so this is less
    /// than the trials' summed time.
    pub fn shard_stepped(
        &self,
        k: usize,
        shards: usize,
        on_episode: &(dyn Fn() + Sync),
    ) -> (Table, Vec<Vec<TrialResult>>, f64) {
        let rows: Vec<usize> = self.shard_rows(k, shards).collect();
        let dist = self.cfg.distance_grid();
        let hgt = self.cfg.height_grid();
        let (nd, nh) = (self.cfg.distances, self.cfg.heights);
        let ng = self.gaits.gaits.len();
        // Runs of consecutive rows with the same (stance, distance), within the shard.
        let mut groups: Vec<std::ops::Range<usize>> = Vec::new();
        for (n, &r) in rows.iter().enumerate() {
            match groups.last_mut() {
                Some(g) if rows[g.start] / nh == r / nh => g.end = n + 1,
                _ => groups.push(n..n + 1),
            }
        }
        let jobs: Vec<(std::ops::Range<usize>, usize)> =
            groups.iter().flat_map(|rg| (0..ng).map(move |g| (rg.clone(), g))).collect();
        let done: Vec<(Vec<TrialResult>, f64)> = jobs
            .par_iter()
            .map(|(rg, g)| {
                let r0 = rows[rg.start];
                let (s, i) = (r0 / (nd * nh), (r0 / nh) % nd);
                let heights: Vec<f64> = rows[rg.clone()].iter().map(|&r| hgt[r % nh]).collect();
                let out = ds::stair_trials(
                    &self.gaits,
                    &self.reference,
                    &self.cfg,
                    &self.stances[s].body,
                    dist[i],
                    &heights,
                    *g,
                );
                for _ in &heights {
                    on_episode();
                }
                out
            })
            .collect();
        let stepped = done.iter().map(|d| d.1).sum::<f64>();
        // Back to row-major (row, gait) order.
        let mut results: Vec<TrialResult> = Vec::with_capacity(rows.len() * ng);
        for (gi, rg) in groups.iter().enumerate() {
            for n in 0..rg.len() {
                for g in 0..ng {
                    results.push(done[gi * ng + g].0[n]);
                }
            }
        }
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
        (t, per_row, stepped)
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
        vec![InputDecl::one("gaits", "the gait file (TOML, e.g. pipelines/gaits.toml through a `source` stage)")]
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
    fn resources(_: &StairsParams) -> Resources {
        // Each shard simulates its trials in parallel (rayon) over the job's cores.
        Resources { cpus: 2, mem_gb: 2.0, time_min: None }
    }
    fn shards(p: &StairsParams) -> usize {
        p.shards.min(p.config().rows()).max(1)
    }
    /// Shard K alone: the shared preparation (stance pool, stable-gait reference:
    /// a function of the base seed) is recomputed, then the shard's rows.
    fn run_shard(p: &StairsParams, ctx: &StageCtx, k: usize, n: usize) -> anyhow::Result<Metrics> {
        let wall = std::time::Instant::now();
        let prep = prepared(p, ctx.seed, ctx.input("gaits")?)?;
        anyhow::ensure!(
            prep.stances.len() == p.stances,
            "stairs_dataset: only {} stances could be sampled, `stances` = {} asked (raise `sample_s` or lower `stances`)",
            prep.stances.len(),
            p.stances
        );
        let rows = prep.shard_rows(k, n).len();
        let pb = ctx.progress((rows * prep.gaits.gaits.len()) as u64, &format!("shard {}/{n}, episodes", k + 1));
        let inc = || pb.inc(1);
        let (t, results, stepped) = prep.shard_stepped(k, n, &inc);
        pb.finish_and_clear();
        data::write_parquet(&data::shard_path(ctx.output("data")?, k), &t, &ctx.file_meta())
            .with_context(|| format!("writing shard {k} of the stair dataset"))?;
        let mut m = Metrics::new();
        m.insert("rows".into(), rows as f64);
        m.insert("sim_seconds".into(), results.iter().flatten().map(|r| r.time_s).sum());
        m.insert("stepped_seconds".into(), stepped);
        for (g, gait) in prep.gaits.gaits.iter().enumerate() {
            let count = |reason| results.iter().filter(|r| r[g].reason == reason).count() as f64;
            m.insert(format!("successes_{}", gait.name), count(ds::Reason::Success));
            m.insert(format!("falls_{}", gait.name), count(ds::Reason::Fall));
        }
        m.insert("wall_seconds".into(), wall.elapsed().as_secs_f64());
        Ok(m)
    }
    /// Moves every shard's `shard=K/` folder into place; rates from the summed counts.
    fn merge(_: &StairsParams, ctx: &StageCtx, parts: &[ShardPart]) -> anyhow::Result<Metrics> {
        let out = ctx.output("data")?;
        for (k, part) in parts.iter().enumerate() {
            let from = part.outputs["data"].join(format!("shard={k}"));
            std::fs::rename(&from, out.join(format!("shard={k}")))
                .with_context(|| format!("moving shard {k} from {}", from.display()))?;
        }
        let gaits = GaitSet::load(ctx.input("gaits")?)?;
        Ok(totals(&parts.iter().map(|s| s.metrics.clone()).collect::<Vec<_>>(), &gaits))
    }
    fn run(p: &StairsParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        // The engine calls `run` only when `shards` gives 1: that shard is the table.
        let m = Self::run_shard(p, ctx, 0, 1)?;
        Ok(totals(&[m], &GaitSet::load(ctx.input("gaits")?)?))
    }
}

/// The stage's metrics from its shards' counts.
fn totals(shards: &[Metrics], gaits: &GaitSet) -> Metrics {
    let sum = |key: &str| shards.iter().map(|s| s.get(key).copied().unwrap_or(0.0)).sum::<f64>();
    let rows = sum("rows");
    let mut m = Metrics::new();
    m.insert("rows".into(), rows);
    m.insert("episodes".into(), rows * gaits.gaits.len() as f64);
    m.insert("sim_seconds".into(), sum("sim_seconds"));
    // Physics actually stepped: trials that share their run up to the stair count it once.
    m.insert("stepped_seconds".into(), sum("stepped_seconds"));
    for gait in &gaits.gaits {
        let n = &gait.name;
        m.insert(format!("success_rate_{n}"), sum(&format!("successes_{n}")) / rows.max(1.0));
        m.insert(format!("fall_rate_{n}"), sum(&format!("falls_{n}")) / rows.max(1.0));
    }
    // Compute time of all shards, on whichever cores ran them.
    let secs = sum("wall_seconds");
    m.insert("wall_seconds".into(), secs);
    m.insert("sim_seconds_per_wall_second".into(), sum("sim_seconds") / secs.max(1e-9));
    m
}

/// The preparation of the last (params, seed, gait file) asked for: shards
/// run in one process (the local executor) share it instead of each
/// recomputing it.
fn prepared(p: &StairsParams, seed: u64, gait_file: &std::path::Path) -> anyhow::Result<Arc<Prepared>> {
    static LAST: std::sync::Mutex<Option<(String, GaitSet, Arc<Prepared>)>> = std::sync::Mutex::new(None);
    let gaits = GaitSet::load(gait_file)?;
    let key = format!("{seed}:{}", serde_json::to_string(p).unwrap_or_default());
    let mut last = LAST.lock().unwrap_or_else(|e| e.into_inner());
    match &*last {
        Some((k, g, prep)) if *k == key && *g == gaits => Ok(prep.clone()),
        _ => {
            let prep = Arc::new(Prepared::new(p, seed, Arc::new(gaits.clone())));
            *last = Some((key, gaits, prep.clone()));
            Ok(prep)
        }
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
