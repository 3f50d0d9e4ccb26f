"""Time scikit-learn's libsvm SVR on the CSVs written by `bench_models --csv-dir DIR`.

python3 crates/driftfuse-models/examples/bench_libsvm.py DIR [N ...]
Same problem as the Rust benchmark: features standardized with the training mean and
population std, RBF kernel, C=10, epsilon=0.01, gamma=0.2, tol=1e-3, shrinking on,
cache 256 MB.
"""
import sys, time
import numpy as np
from sklearn.svm import SVR

d = sys.argv[1]
sizes = [int(v) for v in sys.argv[2:]] or [1000, 3000, 6000]
print(f"{'n':>6} {'fit_s':>10} {'iters':>10} {'n_support':>11} {'rmse_trn':>10} {'rmse_test':>10}")
for n in sizes:
    tr = np.loadtxt(f"{d}/svr_n{n}_train.csv", delimiter=",", skiprows=1)
    te = np.loadtxt(f"{d}/svr_n{n}_test.csv", delimiter=",", skiprows=1)
    x, y, xt, yt = tr[:, :5], tr[:, 5], te[:, :5], te[:, 5]
    m, s = x.mean(axis=0), x.std(axis=0)
    z, zt = (x - m) / s, (xt - m) / s
    svr = SVR(kernel="rbf", C=10.0, epsilon=0.01, gamma=0.2, tol=1e-3, cache_size=256)
    t0 = time.perf_counter()
    svr.fit(z, y)
    fit_s = time.perf_counter() - t0
    r_tr = np.sqrt(np.mean((svr.predict(z) - y) ** 2))
    r_te = np.sqrt(np.mean((svr.predict(zt) - yt) ** 2))
    print(f"{n:>6} {fit_s:>10.3f} {int(svr.n_iter_):>10} {len(svr.support_):>11} {r_tr:>10.5f} {r_te:>10.5f}")
