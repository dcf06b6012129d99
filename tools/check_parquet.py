"""Dev-only: open every Parquet table under datasets/ with pyarrow, DuckDB and polars.

Usage: python3 tools/check_parquet.py [WORKSPACE]. Not used by CI or the product.
"""
import glob, json, os, sys

import duckdb, polars as pl, pyarrow.parquet as pq

root = sys.argv[1] if len(sys.argv) > 1 else "."
files = sorted(glob.glob(os.path.join(root, "datasets", "**", "*.parquet"), recursive=True))
tables = sorted({f.split("/shard=")[0] if "/shard=" in f else f for f in files})
for t in tables:
    sharded = os.path.isdir(t)
    pa_t = pq.read_table(t)  # a folder reads as a hive-partitioned dataset
    pat = os.path.join(t, "*", "*.parquet") if sharded else t
    duck = duckdb.sql(f"select count(*) from read_parquet('{pat}', hive_partitioning={str(sharded).lower()})").fetchall()[0][0]
    pol = pl.read_parquet(pat, hive_partitioning=sharded)
    one = files[[i for i, f in enumerate(files) if f.startswith(t)][0]]
    meta = pq.read_metadata(one).metadata or {}
    keys = sorted(k.decode() for k in meta if k.decode().startswith("gaitlab."))
    units = json.loads(meta.get(b"gaitlab.units", b"{}"))
    assert pa_t.num_rows == duck == pol.height, (t, pa_t.num_rows, duck, pol.height)
    print(f"ok {t}: {pa_t.num_rows} rows, {pa_t.num_columns} cols (pyarrow = duckdb = polars); metadata {keys}; {len(units)} units")
