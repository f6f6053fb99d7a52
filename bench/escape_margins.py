"""The e2 certificate's margins per escape direction at every e2 and re-aim of a scenario.

For each call of plan_emergency in a simulated run: the state (distance from the set's centre,
radius, acceleration and jerk at the switch), then per candidate direction the projection
(p_F - c).d, the ramp's closure C(u0), the table's eps for the state, the eps of the escape's
own flight (where the certificate flew it) and the margin projection - (s_bar + r + C + eps)
with the eps the certificate used (>= 0: certified). The numbers are plan_emergency's own
(its `margins` rows), nothing is recomputed here; first the eps figures with their parts
(follower's table, calm and windy; the leader's eps_L; the monitor's floor). Prints; asserts nothing.
Run: python bench/escape_margins.py [scenario]   (default paper-3-quad)
"""

from __future__ import annotations

import sys

import numpy as np
from ebca.model import rules
from ebca.model.simulator import simulate
from ebca.model.spec import load_spec
from ebca.spec import SCENARIOS


def _print_eps_parts(spec) -> None:
    """The eps figures the margins add, with their parts: the follower's table (calm and windy),
    the leader's eps_L and the runtime monitor's floor."""
    from ebca.model.controller import tracking_error_bound
    from ebca.model.vehicle import leader_bound, monitor_tracking_error_m

    p, pl = spec.follower_quadrotor, spec.leader_quadrotor
    if p is not None:
        b = tracking_error_bound(p, spec.follower_v_max_mps, spec.follower_a_max_mps2)
        print("eps_F " + b.report())
        print("eps_F " + b.bound_report())
    if pl is not None:
        print("eps_L " + leader_bound(pl, spec.leader_v_max_mps).report())
    print(f"monitor eps (the least a certificate adds) = {monitor_tracking_error_m(spec):.4f} m")


def main() -> None:
    name = sys.argv[1] if len(sys.argv) > 1 else "paper-3-quad"
    planner_call = rules.plan_emergency

    def with_margins(t, current, pset, limits, **kw):
        rows: list = []
        plan = planner_call(t, current, pset, limits, margins=rows, **kw)
        c = np.asarray(pset.centre_m, dtype=float)
        d_used = np.round(plan.trajectory.v1_mps / limits.v_max_mps, 3)
        print(f"t = {t:.3f} s: |p_F - c| = {np.linalg.norm(plan.trajectory.position(t) - c):.4f} m, "
              f"certified = {plan.feasible}, direction {d_used}")
        for th, d, proj, closure, eps_table, eps_own, margin in rows:
            own = "      -" if np.isnan(eps_own) else f"{eps_own:7.4f}"
            print(f"  {np.degrees(th):6.1f} deg d = ({d[0]:+.3f}, {d[1]:+.3f}, {d[2]:+.3f})  "
                  f"proj {proj:.4f}  C {closure:.4f}  eps table {eps_table:.4f} own {own}  "
                  f"margin {margin:+.4f}")
        return plan

    spec = load_spec(SCENARIOS / f"{name}.toml")
    _print_eps_parts(spec)
    rules.plan_emergency = with_margins
    try:
        simulate(spec)
    finally:
        rules.plan_emergency = planner_call


if __name__ == "__main__":
    main()
