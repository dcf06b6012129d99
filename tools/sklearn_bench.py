"""Dev-only: time scikit-learn's GaussianProcessClassifier (Laplace, logit,
L-BFGS-B on log-hyperparameters) on the table of benches/gp.rs, rebuilt bit
for bit with the same 64-bit LCG. Prints fit time and log marginal likelihood.

    python3 tools/sklearn_bench.py [--n 1000] [--d 19] [--reps 3] [--l0 L]

The kernel starts at sf² = 1 and length scale --l0, by default √d as in
gpc_train and benches/gp.rs. For one-thread timings set
OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1.
"""
import argparse
import time

import numpy as np
from sklearn.gaussian_process import GaussianProcessClassifier
from sklearn.gaussian_process.kernels import ConstantKernel, RBF

M64 = (1 << 64) - 1


def bench_table(n, d):
    state = 20081
    xs, ys = [], []
    for _ in range(n):
        row = []
        for _ in range(d):
            state = (state * 6364136223846793005 + 1442695040888963407) & M64
            row.append((state >> 11) / float(1 << 53) * 4.0 - 2.0)
        state = (state * 6364136223846793005 + 1442695040888963407) & M64
        noise = (state >> 11) / float(1 << 53) - 0.5
        s = row[0] + 0.8 * row[1] * row[2] - 0.5 * row[3] + 1.5 * noise
        ys.append(1.0 if s > 0.0 else -1.0)
        xs.append(row)
    return np.array(xs), np.array(ys)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--d", type=int, default=19)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--l0", type=float, default=None)
    a = ap.parse_args()
    x, y = bench_table(a.n, a.d)
    try:
        from threadpoolctl import threadpool_info
        print("blas:", [(i.get("internal_api"), i.get("num_threads"), i.get("architecture")) for i in threadpool_info()])
    except ImportError:
        pass
    times, cpus = [], []
    for _ in range(a.reps):
        k = ConstantKernel(1.0) * RBF(a.l0 if a.l0 is not None else a.d ** 0.5)
        t0, c0 = time.perf_counter(), time.process_time()
        gpc = GaussianProcessClassifier(kernel=k).fit(x, y)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    # CPU time (all threads of this process) is the steadier figure on a shared machine.
    print(f"sklearn n={a.n} d={a.d}: fit {min(times):.3f} s (min of {a.reps}: {', '.join(f'{t:.3f}' for t in times)}), "
          f"cpu {min(cpus):.3f} s (min; {', '.join(f'{t:.3f}' for t in cpus)}), "
          f"lml {gpc.log_marginal_likelihood_value_:.6f}, kernel {gpc.kernel_}")


if __name__ == "__main__":
    main()
