#!/usr/bin/env python3
"""Reference numbers for gpudem's Gaussian process (src/doe/gp.rs), from scikit-learn's
GaussianProcessRegressor: the same data, the same kernel, the same hyperparameters.

    python3 -m venv /tmp/skl && /tmp/skl/bin/pip install scikit-learn
    /tmp/skl/bin/python tests/data/gp/make_reference.py > tests/data/gp/reference.json

Kernel: signal_variance x RBF(length_scales, one per input) + WhiteKernel(noise_variance);
the prior mean is the data's mean (sklearn is given y - mean(y) with normalize_y=False).
"""
import json
import sys

import numpy as np
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

rng = np.random.default_rng(20261224)
n, d = 15, 2
X = rng.uniform(-1.0, 1.0, size=(n, d))
# Five of the points run again (replicates: the same inputs, fresh noise), so that the
# noise variance can be estimated from them (pure error) rather than assumed.
X = np.vstack([X, X[:5]])
f = 30.0 + 3.0 * np.sin(2.0 * X[:, 0]) + 1.5 * X[:, 1] ** 2
y = f + rng.normal(0.0, 0.4, size=len(f))
groups = {}
for i, row in enumerate(map(tuple, X)):
    groups.setdefault(row, []).append(i)
sspe = sum(((y[g] - y[g].mean()) ** 2).sum() for g in groups.values() if len(g) > 1)
dfpe = sum(len(g) - 1 for g in groups.values())
pure_error_variance = float(sspe / dfpe)
Xt = rng.uniform(-1.2, 1.2, size=(6, d))
mu = float(y.mean())
yc = y - mu

fixed = {"signal_variance": 4.2, "length_scales": [0.7, 1.4], "noise_variance": 0.09}
k = (ConstantKernel(fixed["signal_variance"], "fixed")
     * RBF(fixed["length_scales"], "fixed")
     + WhiteKernel(fixed["noise_variance"], "fixed"))
gp = GaussianProcessRegressor(kernel=k, optimizer=None, normalize_y=False, alpha=0.0)
gp.fit(X, yc)
m, s = gp.predict(Xt, return_std=True)

bounds = {"signal_variance": [1e-2, 1e3], "length_scales": [1e-2, 1e2], "noise_variance": [1e-6, 1e1]}
k2 = (ConstantKernel(1.0, bounds["signal_variance"])
      * RBF([1.0, 1.0], bounds["length_scales"])
      + WhiteKernel(0.1, bounds["noise_variance"]))
gp2 = GaussianProcessRegressor(kernel=k2, normalize_y=False, alpha=0.0, n_restarts_optimizer=20,
                               random_state=0)
gp2.fit(X, yc)
p = gp2.kernel_.get_params()
k3 = (ConstantKernel(1.0, bounds["signal_variance"])
      * RBF([1.0, 1.0], bounds["length_scales"])
      + WhiteKernel(pure_error_variance, "fixed"))
gp3 = GaussianProcessRegressor(kernel=k3, normalize_y=False, alpha=0.0, n_restarts_optimizer=20,
                               random_state=0)
gp3.fit(X, yc)
p3 = gp3.kernel_.get_params()
json.dump({
    "generator": f"scikit-learn {sklearn.__version__}, tests/data/gp/make_reference.py",
    "x": X.tolist(), "y": y.tolist(), "x_test": Xt.tolist(),
    "fixed": fixed,
    "fixed_log_marginal_likelihood": float(gp.log_marginal_likelihood_value_),
    "fixed_mean": (m + mu).tolist(),
    # sklearn's std includes the white noise at the test points: the latent variance is
    # std^2 - noise_variance.
    "fixed_latent_variance": (s ** 2 - fixed["noise_variance"]).tolist(),
    "bounds": bounds,
    "fitted": {
        "signal_variance": float(p["k1__k1__constant_value"]),
        "length_scales": [float(v) for v in np.atleast_1d(p["k1__k2__length_scale"])],
        "noise_variance": float(p["k2__noise_level"]),
    },
    "fitted_log_marginal_likelihood": float(gp2.log_marginal_likelihood_value_),
    "pure_error_variance": pure_error_variance,
    "pure_error_dof": dfpe,
    "fitted_given_noise": {
        "signal_variance": float(p3["k1__k1__constant_value"]),
        "length_scales": [float(v) for v in np.atleast_1d(p3["k1__k2__length_scale"])],
        "noise_variance": pure_error_variance,
    },
    "fitted_given_noise_log_marginal_likelihood": float(gp3.log_marginal_likelihood_value_),
}, sys.stdout, indent=1)
print()
