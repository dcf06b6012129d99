"""Dev-only (not used by the product or CI): learner settings of a tuning workspace against one
reference setting, seed by seed, from the `policy_eval` metrics in datasets/. The report's
learner-settings table compares each setting with the best of its kind; this compares with a
setting you name (for example the one without the option under test).
  python3 tools/paired_settings.py REFERENCE SETTING... [--iteration N] [--metric NAME] [--seeds 100-104]
  e.g. python3 tools/paired_settings.py step_ref step_int30 step_int100 (after
       `pipeline run all -p pipelines/tune_memory.toml`)
Only the learner seeds in --seeds count (default 100-104, the tuning seeds of the tune_*.toml
files): the paper pipeline writes evaluations of the same stage names for seeds 0-9 into the
same datasets/ directory. Prints, per setting, the mean over seeds at iterations 1..N, and the mean paired difference
(setting − reference) at iteration N with its 95 % t-interval over the seeds both have."""
import glob, json, re, statistics, sys

args = sys.argv[1:]
def option(name, default):
    if name in args:
        i = args.index(name); v = args[i + 1]; del args[i:i + 2]; return v
    return default
last = int(option('--iteration', '3'))
metric = option('--metric', 'mean_abs_roll_error_deg')
lo, hi = (int(v) for v in option('--seeds', '100-104').split('-'))
seeds = {str(v) for v in range(lo, hi + 1)}
if len(args) < 2:
    sys.exit(__doc__)
# two-sided 95 % Student t quantiles, df 1..10
T95 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228]

def runs(setting, it):
    out = {}
    for path in glob.glob(f'datasets/{setting}_eval{it}@*/metrics.json'):
        seed = re.search(r'@([^/]+)/metrics.json$', path).group(1)
        if seed in seeds:
            out[seed] = json.load(open(path))[metric]
    return out

ref = runs(args[0], last)
if not ref:
    sys.exit(f'no datasets/{args[0]}_eval{last}@*/metrics.json: run the pipeline first')
for s in args:
    means = []
    for it in range(1, last + 1):
        r = runs(s, it)
        means.append(f'{statistics.mean(r.values()):.3f}' if r else '—')
    line = f'{s}: ' + ' / '.join(means)
    mine = runs(s, last)
    d = [mine[k] - ref[k] for k in sorted(mine) if k in ref]
    if s != args[0] and len(d) >= 2:
        m = statistics.mean(d); h = T95[len(d) - 2] * statistics.stdev(d) / len(d) ** 0.5
        below = sum(x < 0 for x in d)
        line += f'; iteration {last} − {args[0]}: {m:+.3f} [{m - h:+.3f}, {m + h:+.3f}] over {len(d)} seeds, lower on {below}'
    print(line)
