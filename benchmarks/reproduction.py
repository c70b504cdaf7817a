"""Evidence behind results/REPRODUCTION.md: run ``python benchmarks/reproduction.py``.

Prints (1) the linear-regime gain argument for Table II, (2) the hoop-inertia factor kc
fitted row by row to the printed Beta column of Table II, (3) the same fit for the
cart-pole's half-length l against Table I, and (4) the spread of each fit.
"""

import math

import numpy as np
from scipy.optimize import brentq

from pdfbench import models, plan_beta
from pdfbench.paper import TABLE_I, TABLE_II


def fit(system, name, lo, hi, table, k):
    def f(v):
        return plan_beta(models.make(system, **{name: v}), k * math.pi).J / table[k][1] - 1

    return brentq(f, lo, hi, xtol=1e-12)


def main():
    bb = models.ballbot()
    m, mp, R, l, g = (bb.params[k] for k in ("m", "mp", "R", "l", "g"))
    Jc = (4 / 3 * m + mp) * R**2
    ratio = TABLE_II[2][1] / plan_beta(bb, 2 * math.pi).J
    print("Table II, 2pi row: printed J / as-printed J =", f"{ratio:.5f}")
    print("  linear regime: J ~ q_max^2, q_max ~ (J_c - mp R l) / (mp g l)")
    need = (Jc - mp * R * l) * math.sqrt(ratio)
    print(f"  as printed J_c - mp R l = {Jc - mp * R * l:.5f} kg m^2; needed {need:.5f}")
    print(f"  => kc * m = {(need + mp * R * l) / R**2 - mp:.4f} kg (printed: 4/3 * 2 = 2.6667)")
    kcs = [fit("ballbot", "kc", 1.0, 2.5, TABLE_II, k) for k in sorted(TABLE_II)]
    print("kc fitted to each printed Beta row of Table II:")
    for k, v in zip(sorted(TABLE_II), kcs, strict=True):
        print(f"  {k:2d}pi: kc = {v:.5f}")
    print(f"  mean {np.mean(kcs):.5f}, spread {np.ptp(kcs):.5f}; 5/3 = {5 / 3:.5f}")
    ls = [fit("cartpole", "l", 0.03, 0.2, TABLE_I, k) for k in sorted(TABLE_I) if k >= 8]
    print("cart-pole l fitted to printed Beta rows 8pi..20pi of Table I (printed l = 0.1 m):")
    print("  " + ", ".join(f"{v:.4f}" for v in ls), f"-> mean {np.mean(ls):.4f} m")
    # J_p = mp l^2 (point mass) instead of 4/3 mp l^2 is l_eff = 0.75 l in eq. (44)
    dev = plan_beta(models.cartpole(l=0.075), 20 * math.pi).J / TABLE_I[20][1] - 1
    print(f"point-mass pendulum (J_p = mp l^2, i.e. l = 0.075 m): 20pi Beta row off by {dev:+.2e}")


if __name__ == "__main__":
    main()
