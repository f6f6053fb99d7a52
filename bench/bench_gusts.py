"""Gusts against the follower's tracking tables (proofs/README 12, "gusts"; issue 9 item 4).

Flies the escape family (50 escapes, 44 of them cut in mid-manoeuvre) under random gusts the
tables never flew (other seeds and time constants than controller.gusty_flights; |f| <= f_bar,
model/quadrotor.py gust_forces_n) and prints how often the flown error exceeds the family's entry
for its state, the bound's entry, and how often sup|delta| exceeds the windy premise.

    python bench/bench_gusts.py [seeds per time constant, default 5]
"""

from __future__ import annotations

import sys
import time

import numpy as np
from ebca.model.controller import (
    CUT_FRACTIONS,
    _residual_of,
    escape_cases,
    fly_kernel,
    initial_state,
    kernel_args,
    reference_table,
    tracking_error_bound,
)
from ebca.model.flatness import derivatives_upto
from ebca.model.quadrotor import QuadrotorParams, gust_forces_n

TIME_CONSTANTS_S = (0.02, 0.1, 0.5, 2.0)  # none of controller.GUST_TIME_CONSTANTS_S


def main(seeds: int = 5) -> None:
    p = QuadrotorParams(disturbance_bound_n=0.5)
    v, a = 1.2, 11.5
    t0 = time.perf_counter()
    b = tracking_error_bound(p, v, a)
    print(f"tables: {b.cases} escapes, {b.wind_cases} constant-wind and {b.gust_cases} gust flights "
          f"({time.perf_counter() - t0:.1f} s)")
    cases = escape_cases(v, a, cut_fractions=CUT_FRACTIONS)
    dt, sub, gains, consts, minv, lo, hi, tt = kernel_args(p, wind_n=np.zeros(3))
    n = int(round((0.3 + 2 * v * 2.4609375 / a + 1.5) / dt))
    ts = dt * np.arange(n + 1)
    over_family = over_bound = over_delta = total = 0
    ratio_family = ratio_bound = ratio_delta = 0.0
    where_delta = (0.0, 0.0, 0.0, 0.0)
    for ci, (tr, f) in enumerate(cases):
        x0, tab, ref_p = initial_state(tr, 0.0, p), reference_table(tr, ts[:-1], p), tr.position(ts)
        d = derivatives_upto(tr, ts, 2)
        a0 = f * a
        j0 = float(np.linalg.norm(tr.derivative(0.3 - 1e-9, 3))) if f > 0 else 0.0
        k = b._entry(a0, j0)
        dbar = max(b._pick(k, b.accel_residual_wind_at_rest_mps2, b.accel_residual_wind_by_cut_mps2),
                   b.zoh_residual_derived_mps2)
        fam, bnd = b.eps_at_state(a0, j0), b.bound_at_state(a0, j0)
        for s in range(seeds):
            for tc in TIME_CONSTANTS_S:
                seed = 10**6 + 977 * ci + 13 * s + int(tc * 100)
                W = gust_forces_n(ts[:-1], p.disturbance_bound_n, seed, tc)
                st, _ = fly_kernel(x0, dt, sub, np.hstack([tab, W]), gains, consts, minv, lo, hi, tt)
                X = np.vstack([x0[None], st])
                e = float(np.max(np.linalg.norm(X[:, :3] - ref_p, axis=1)))
                dd = float(np.max(_residual_of(d, X, p, W)))
                total += 1
                over_family += e > fam + 1e-9
                over_bound += e > bnd + 1e-9
                over_delta += dd > dbar + 1e-9
                ratio_family, ratio_bound = max(ratio_family, e / fam), max(ratio_bound, e / bnd)
                if dd / dbar > ratio_delta:
                    ratio_delta, where_delta = dd / dbar, (f, tc, dd, dbar)
    print(f"{total} unseen gust flights: error above the family entry {over_family} (worst "
          f"{ratio_family:.3f} x entry), above the bound {over_bound} (worst {ratio_bound:.3f} x); "
          f"sup|delta| above the windy premise {over_delta} (worst {ratio_delta:.3f} x: "
          f"{where_delta[2]:.2f} against {where_delta[3]:.2f} m/s^2, cut-in at {where_delta[0]:g} a_max, "
          f"gust time constant {where_delta[1]:g} s); "
          f"{time.perf_counter() - t0:.0f} s in all")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
