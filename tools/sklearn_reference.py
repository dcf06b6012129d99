"""Dev-only: reference numbers for the Laplace-logit classifier from
scikit-learn's GaussianProcessClassifier (fixed kernel, optimizer=None).

Run once (pip install scikit-learn) and paste the printed Rust constant into
src/gp/tests.rs (`SKLEARN_REFERENCE`). CI never runs this script.

The data are exact binary fractions, built identically in Rust
(`sklearn_data` in src/gp/tests.rs), so both sides see bit-identical inputs.
"""
import numpy as np
import sklearn
from sklearn.gaussian_process import GaussianProcessClassifier
from sklearn.gaussian_process.kernels import ConstantKernel, RBF


def data():
    n = 24
    x = np.array([[((i * 37) % 23) / 23.0 * 4.0 - 2.0, ((i * 11) % 17) / 17.0 * 2.0 - 1.0] for i in range(n)])
    y = np.array([1.0 if (np.sin(2.0 * a) + b > 0.1) != (i % 7 == 0) else -1.0 for i, (a, b) in enumerate(x)])
    return x, y


def main():
    x, y = data()
    xt = np.array([[0.3, -0.2], [1.7, 0.9], [-1.2, 0.4]])
    rows = []
    for ell, sf2 in [(1.0, 1.0), (0.6, 4.0), (2.5, 0.5)]:
        k = ConstantKernel(sf2) * RBF(ell)
        gpc = GaussianProcessClassifier(kernel=k, optimizer=None).fit(x, y)
        lml = gpc.log_marginal_likelihood_value_
        # theta of Constant * RBF is [log sf2, log ell]
        _, grad = gpc.log_marginal_likelihood(np.log([sf2, ell]), eval_gradient=True)
        p = gpc.predict_proba(xt)[:, 1]
        fm, _ = gpc.base_estimator_.latent_mean_and_variance(xt)
        rows.append((ell, sf2, float(lml), float(grad[1]), float(grad[0]), [float(v) for v in p], [float(v) for v in fm]))
    print(f"// scikit-learn {sklearn.__version__}, numpy {np.__version__}; labels {''.join('+' if v > 0 else '-' for v in y)}")
    print("// (length_scale, signal_variance, lml, dlml/dln_ell, dlml/dln_sf2, [p(+1) at 3 test points], [latent mean there])")
    print("const SKLEARN_REFERENCE: [(f64, f64, f64, f64, f64, [f64; 3], [f64; 3]); 3] = [")
    for ell, sf2, lml, g_ell, g_sf2, p, fm in rows:
        print(f"    ({ell!r}, {sf2!r}, {lml!r}, {g_ell!r}, {g_sf2!r}, [{p[0]!r}, {p[1]!r}, {p[2]!r}], [{fm[0]!r}, {fm[1]!r}, {fm[2]!r}]),")
    print("];")


if __name__ == "__main__":
    main()
