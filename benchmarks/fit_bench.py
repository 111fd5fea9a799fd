"""Learning benchmark of ``ds_jax.fuzzy.fit`` (issue 22) against an installable ANFIS peer.

Measured in one run, on the same data:

* **Mackey-Glass** (Jang 1993): inputs x(t-18), x(t-12), x(t-6), x(t) -> x(t+6),
  t = 118..1117, first 500 pairs train, last 500 test; ``fuzzy.genfis`` (2 Bell terms per
  input, 16 rules, 104 parameters) then ``fuzzy.fit`` with hybrid learning; NDEI on the
  test half beside the paper's 0.007;
* **fpeaks** (fuzzylite's MATLAB ANFIS model of ``peaks``, grid RMSE 0.274 on 41 x 41 in
  [-3, 3]^2): its shape parameters perturbed by +-25 %, ``fit`` on 2,000 samples of
  ``peaks``; grid RMSE and seconds (target <= 0.274 within 3 minutes);
* the peer, ``anfis-toolbox`` (``ANFISRegressor``, hybrid, pure numpy), on the same
  Mackey-Glass split with the same MFs count and epochs, when installed
  (``pip install anfis-toolbox``; not a dependency of ds_jax).

Usage::

    python benchmarks/fit_bench.py            # ~ minutes on the 2-core CPU
    python benchmarks/fit_bench.py --steps 100 --no-write   # smoke run

Writes the ``fit_bench`` section of ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from _common import machine_summary, markdown_table, plain_table, utc_now, write_markdown_section

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
FPEAKS = REPO.parent / "shared" / "data" / "fuzzylite" / "fuzzylite-main" / "takagi-sugeno" / \
    "matlab" / "fpeaks.fll"
PAPER_NDEI = 0.007


def peaks(x, y):
    """MATLAB's ``peaks``, closed form."""
    return (3 * (1 - x) ** 2 * np.exp(-x ** 2 - (y + 1) ** 2)
            - 10 * (x / 5 - x ** 3 - y ** 5) * np.exp(-x ** 2 - y ** 2)
            - np.exp(-(x + 1) ** 2 - y ** 2) / 3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=500, help="fit steps / peer epochs (Jang: 500)")
    ap.add_argument("--fpeaks-steps", type=int, default=300)
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--out", default=str(REPO / "docs" / "benchmarks.md"))
    args = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, str(REPO))
    from ds_jax import fuzzy

    rows = []
    X, y = fuzzy.mackey_glass_pairs()
    Xtr, ytr, Xte, yte = X[:500], y[:500], X[500:], y[500:]

    def ndei(pred, target):
        return float(np.sqrt(np.mean((pred - target) ** 2)) / np.std(target))

    eng = fuzzy.genfis(Xtr, ytr, n_terms=2, kind="Bell")
    t0 = time.perf_counter()
    res = fuzzy.fit(eng, Xtr, ytr, steps=args.steps, validation=0, learning_rate=0.01)
    secs = time.perf_counter() - t0
    n_params = fuzzy.param_space(eng).size
    rows.append(["Mackey-Glass (Jang 1993)", "ds_jax fuzzy.fit (hybrid, Adam 0.01)",
                 f"{n_params}", f"{res.steps}",
                 f"{ndei(fuzzy.evaluate(res.engine, Xtr)[:, 0], ytr):.4f}",
                 f"{ndei(fuzzy.evaluate(res.engine, Xte)[:, 0], yte):.4f}",
                 f"paper {PAPER_NDEI}", f"{secs:.1f}"])
    try:
        from anfis_toolbox import ANFISRegressor

        peer = ANFISRegressor(n_mfs=2, mf_type="bell", optimizer="hybrid", epochs=args.steps,
                              random_state=0)
        t0 = time.perf_counter()
        peer.fit(Xtr, ytr)
        psecs = time.perf_counter() - t0
        rows.append(["Mackey-Glass (Jang 1993)", "anfis-toolbox ANFISRegressor (hybrid)", "-",
                     f"{args.steps}", f"{ndei(np.ravel(peer.predict(Xtr)), ytr):.4f}",
                     f"{ndei(np.ravel(peer.predict(Xte)), yte):.4f}", f"paper {PAPER_NDEI}",
                     f"{psecs:.1f}"])
    except Exception as e:  # noqa: BLE001 - the peer is optional; its failure is reported as a row
        rows.append(["Mackey-Glass (Jang 1993)", f"anfis-toolbox: {type(e).__name__}: {e}"[:80],
                     "-", "-", "-", "-", "-", "-"])

    if FPEAKS.exists():
        fp = fuzzy.load_fll(FPEAKS)
        g = np.linspace(-3, 3, 41)
        G = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
        z = peaks(G[:, 0], G[:, 1])

        def grid_rmse(e):
            return float(np.sqrt(np.mean((fuzzy.evaluate(e, G)[:, 0] - z) ** 2)))

        rng = np.random.default_rng(0)

        def shake(vp):
            return vp._replace(terms=tuple(np.concatenate([t[:-1] * (1 + rng.uniform(
                -0.25, 0.25, t.size - 1)), t[-1:]]) for t in map(np.asarray, vp.terms)))

        pert = fp.replace(params=fp.params._replace(inputs=tuple(map(shake, fp.params.inputs))))
        Xs = rng.uniform(-3, 3, (2000, 2))
        t0 = time.perf_counter()
        r = fuzzy.fit(pert, Xs, peaks(Xs[:, 0], Xs[:, 1]), steps=args.fpeaks_steps)
        secs = time.perf_counter() - t0
        rows.append(["fpeaks, +-25 % perturbed, 2,000 samples", "ds_jax fuzzy.fit (hybrid)",
                     f"{r.space.size}", f"{r.steps}", "-",
                     f"grid RMSE {grid_rmse(r.engine):.4f} (perturbed {grid_rmse(pert):.2f})",
                     f"MATLAB {grid_rmse(fp):.3f}, target <= 0.274 in 180 s", f"{secs:.1f}"])
    headers = ["task", "method", "params", "steps", "train NDEI", "test NDEI / grid RMSE",
               "reference", "seconds"]
    print(plain_table(headers, rows))
    if not args.no_write:
        body = (f"## fit_bench: learning from data (issue 22)\n\n{utc_now()}, "
                f"{machine_summary()}. `python benchmarks/fit_bench.py --steps {args.steps}`; "
                "seconds include compilation.\n\n" + markdown_table(headers, rows) + "\n")
        write_markdown_section(Path(args.out), "fit_bench", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
