"""Why the e2 escape of a quadrotor starts at zero acceleration (proofs/README sections 3, 12).

Prints, for the default quadrotor and the shipped paper-3-quad limits (V_L 0.8, V_F 1.2,
A_F 11.5 m/s^2; measured on a loaded machine where times are shown):

1. the closure C of the escape ebca flies (velocity ramp from zero acceleration) and of the
   alternative, an escape handed over in acceleration (C^2: it starts with the vehicle's
   acceleration a0, which falls as a0 (1 - S(t/T_h)) while the ramp aims at v1 - a0 T_h/2),
   derived with sympy, worst case over |v0| <= V_F, |a0| <= A_F;
2. the rotor speeds that hand-over needs from |a0| = A_F (flatness), against n in [0, 124];
3. the tracking error of the escape ebca flies, by the acceleration the vehicle has when it
   starts (the table the e2 certificate uses: TrackingBound.eps_at_state, by acceleration and jerk).

Usage: python bench/bench_escape_handover.py
"""

from __future__ import annotations

import time

import numpy as np
import sympy as sp
from ebca.model.controller import tracking_error_bound
from ebca.model.flatness import plan_feasible
from ebca.model.planner import escape_closure_m, flee_ramp_time_s
from ebca.model.quadrotor import QuadrotorParams
from ebca.model.trajectory import Trajectory, smoothstep, smoothstep_integral

V_L, V_F, A_F = 0.8, 1.2, 11.5


def closure_handover_symbolic(gamma: sp.Rational) -> tuple[float, float]:
    """(C, s*) of the C^2 hand-over escape at u0 = -V_F, alpha0 = a0 . d = -A_F, T_h = gamma T.

    Along the flee direction d the follower's speed is
    u = u0 + alpha0 T_h B(t/T_h) + S(t/T) (V_F - u0 - alpha0 T_h / 2), B(x) = x - Int_0^x S
    (1/2 after 1); the loss L(t) = Int_0^t (V_L - u) falls with u0 and with alpha0 (both
    partial derivatives are <= 0), so the worst case is the corner, and C = max_t L(t).
    """
    x = sp.symbols("x", nonnegative=True)
    S = 126 * x**5 - 420 * x**6 + 540 * x**7 - 315 * x**8 + 70 * x**9
    Sig = sp.integrate(S, (x, 0, x))
    vl, vf, af = (sp.Rational(v).limit_denominator() for v in (V_L, V_F, A_F))
    T = 2 * vf * sp.Rational(315, 128) / af
    Th = gamma * T
    u0, al = -vf, -af
    # t = T x on [0, min(T, T_h)]: both the ramp and the hand-over are running (gamma >= 1 here)
    B = x * T / Th - Sig.subs(x, x * T / Th)
    u = u0 + al * Th * B + S * (vf - u0 - al * Th / 2)
    dL = vl - u  # dL/dt
    xs = sp.nsolve(dL, x, 0.7)
    L = T * sp.integrate(dL, (x, 0, xs))
    return float(L), float(xs)


class HandoverFlee(Trajectory):
    """The C^2 hand-over escape from the origin (position is not needed by the flatness check:
    order 0 is returned as zeros)."""

    def __init__(self, v0, v1, a0, t0, T, Th) -> None:
        self.v0, self.v1, self.a0, self.t0, self.T, self.Th = map(np.asarray, (v0, v1, a0, t0, T, Th))

    def _derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        dt = t - self.t0
        tau, sig = dt / self.T, dt / self.Th
        dv = self.v1 - self.v0 - self.a0 * self.Th / 2
        if order == 0:
            return np.zeros((len(t), 3))
        if order == 1:
            B = np.clip(sig, 0, None) - smoothstep_integral(np.clip(sig, 0, None))
            return self.v0 + np.outer(B * self.Th, self.a0) + np.outer(smoothstep(tau), dv)
        if order == 2:
            return np.outer(1 - smoothstep(sig), self.a0) + np.outer(smoothstep(tau, 1) / self.T, dv)
        k = order
        return (-np.outer(smoothstep(sig, k - 2) / self.Th ** (k - 2), self.a0)
                + np.outer(smoothstep(tau, k - 1) / self.T ** (k - 1), dv))


def main() -> None:
    P = QuadrotorParams(disturbance_bound_n=0.5)  # the shipped paper-3-quad value
    T = flee_ramp_time_s(V_F, A_F)
    c0 = escape_closure_m(V_L, V_F, A_F)
    print(f"ramp T = {T:.4f} s; closure of the escape ebca flies (zero initial acceleration): C = {c0:.4f} m")
    for g in (1, sp.Rational(3, 2)):
        c, xs = closure_handover_symbolic(sp.nsimplify(g))
        print(f"C^2 hand-over, T_h = {float(g):g} T, worst |a0| <= A_F: C = {c:.4f} m (s* = {xs:.3f}): "
              f"+{c - c0:.4f} m")
    d, side = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    worst_hi, worst_lo = 0.0, 1e9
    for a0 in (A_F * side, -A_F * d, A_F * d):
        for v0 in (np.zeros(3), -V_F * d):
            tr = HandoverFlee(v0, V_F * d, a0, 0.0, T, T)
            rep = plan_feasible(tr, 0.0, T + 0.2, P, 0.002)
            worst_hi, worst_lo = max(worst_hi, rep.n_peak_rps), min(worst_lo, rep.n_min_rps)
    print(f"that hand-over from |a0| = A_F needs rotor speeds up to {worst_hi:.1f} rev/s and down to "
          f"{worst_lo:.1f} (n^2 < 0) against [{P.n_min_rps:g}, {P.n_max_rps:g}]: not flyable within T")
    t0 = time.perf_counter()
    b = tracking_error_bound(P, V_F, A_F)
    print(f"tracking error of the escape ebca flies ({time.perf_counter() - t0:.1f} s, loaded machine):")
    print("  " + b.report())
    for a in (0.0, 2.0, 5.0, 8.0, A_F):
        print(f"  eps at |a0| = {a:5.2f} m/s^2, zero jerk: {b.eps_at_state(a, 0.0):.4f} m")
    print(f"paper-3-quad line: C + eps_F(worst) = {c0 + b.eps_m:.4f} m; "
          f"from cruise (a0 = 0): {c0 + b.eps_at_state(0.0, 0.0):.4f} m "
          "(e_bar = 0.5; leader part not included)")


if __name__ == "__main__":
    main()
