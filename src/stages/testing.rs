//! Small generic kinds for trying the engine (and its tests) without science:
//! `synth` writes a seeded random table, `scale` multiplies a column,
//! `sleep` waits (to test crash safety and concurrency).

use anyhow::Context;
use rand::{Rng, SeedableRng};

use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};

crate::stage_params! {
    pub struct SynthParams {
        /// Number of rows.
        rows: usize = 100, unit "rows";
        /// Mean of column `x`.
        mean: f64 = 0.0, unit "1";
    }
}

pub struct Synth;

impl Stage for Synth {
    const KIND: &'static str = "synth";
    const VERSION: u32 = 1;
    const DOC: &'static str = "a seeded random table (columns row, x, y) for trying pipelines";
    type Params = SynthParams;
    fn inputs() -> Vec<InputDecl> {
        vec![]
    }
    fn outputs(_: &SynthParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset("data", "data.parquet", "columns row, x (mean `mean`), y = 2x + noise")]
    }
    fn run(p: &SynthParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(ctx.stream_seed("synth"));
        let x: Vec<f64> = (0..p.rows).map(|_| p.mean + rng.random::<f64>() - 0.5).collect();
        let y: Vec<f64> = x.iter().map(|x| 2.0 * x + 0.1 * (rng.random::<f64>() - 0.5)).collect();
        let t = Table::new().i64("row", "", (0..p.rows as i64).collect()).f64("x", "1", x.clone()).f64("y", "1", y);
        data::write_parquet(ctx.output("data")?, &t, &ctx.file_meta())?;
        Ok(Metrics::from([
            ("rows".into(), p.rows as f64),
            ("x_mean".into(), x.iter().sum::<f64>() / p.rows.max(1) as f64),
        ]))
    }
}

crate::stage_params! {
    pub struct ScaleParams {
        /// Column to scale.
        column: String = "x".to_string(), unit "";
        /// Factor.
        factor: f64 = 1.0, unit "1";
    }
}

pub struct Scale;

impl Stage for Scale {
    const KIND: &'static str = "scale";
    const VERSION: u32 = 1;
    const DOC: &'static str = "multiplies one numeric column of a table by a factor";
    type Params = ScaleParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::one("data", "a Parquet table")]
    }
    fn outputs(_: &ScaleParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset("data", "data.parquet", "the input table with the column scaled")]
    }
    fn run(p: &ScaleParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let path = ctx.input("data")?;
        let df = data::read_table(path)?;
        let v = data::column_f64(&df, &p.column, path)?;
        let scaled: Vec<f64> = v.iter().map(|x| x * p.factor).collect();
        let sum: f64 = scaled.iter().sum();
        let t = Table::new().f64(&p.column, "1", scaled);
        data::write_parquet(ctx.output("data")?, &t, &ctx.file_meta()).context("writing the scaled table")?;
        Ok(Metrics::from([("sum".into(), sum)]))
    }
}

crate::stage_params! {
    pub struct SleepParams {
        /// How long to wait.
        seconds: f64 = 1.0, unit "s";
        /// Bytes of output to write (in 1 MiB chunks, slowly, to test crash safety).
        bytes: u64 = 1024, unit "B";
        /// Fail instead of succeeding.
        fail: bool = false, unit "";
    }
}

pub struct Sleep;

impl Stage for Sleep {
    const KIND: &'static str = "sleep";
    const VERSION: u32 = 1;
    const DOC: &'static str = "waits, writes `bytes` bytes to `out.bin` along the way (for engine tests)";
    type Params = SleepParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl { name: "after", required: false, many: true, doc: "upstream outputs to wait for" }]
    }
    fn outputs(_: &SleepParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset("out", "out.bin", "bytes derived from the seed")]
    }
    fn run(p: &SleepParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        use std::io::Write;
        let t0 = std::time::Instant::now();
        let mut f = std::io::BufWriter::new(std::fs::File::create(ctx.output("out")?)?);
        let chunk = 1 << 20;
        let chunks = p.bytes.div_ceil(chunk).max(1);
        let pause = std::time::Duration::from_secs_f64(p.seconds / chunks as f64);
        let fill = (ctx.seed % 251) as u8;
        let mut left = p.bytes;
        for _ in 0..chunks {
            let n = left.min(chunk) as usize;
            f.write_all(&vec![fill; n])?;
            left -= n as u64;
            std::thread::sleep(pause);
        }
        f.flush()?;
        if p.fail {
            anyhow::bail!("failed on purpose (fail = true)");
        }
        // `wall_seconds` varies between equal reruns: it is a timing metric, not content.
        Ok(Metrics::from([("seconds".into(), p.seconds), ("wall_seconds".into(), t0.elapsed().as_secs_f64())]))
    }
}
