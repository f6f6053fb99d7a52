"""The accel_ball prediction set as the prover reads it (issue 14: "AccelBall's growth is not read").

set_soundness and event_search_sound decide the speed ball (SpeedBall.radius); a spec with
`scenario.prediction_set = "accel_ball"` flies the intersection of that ball with
B(p_s + v_s (t - t_s), r_0 + a_L (t - t_s)^2 / 2) (model/prediction.AccelBall). This
obligation reads that ball's own formulas (AccelBall.acc_centre_offset, .acc_radius and
.growth_rate_bound, evaluated on sympy symbols) and decides, by z3 over the reals:

1. containment: a leader with |v| <= v_L,max and |a| <= a_L, sampled exactly (position and
   velocity) at its true send time t_0, is inside the acceleration ball for every t >= t_0,
   whatever the stamp t_s the follower's edges date the sample with: t_s - t_0 = e in the
   range the model's dating rule (rules.data_time_s, read on symbols) gives for the
   channel's delays. The true position is p_0 + v (t - t_0) + D, |D| <= a_L (t - t_0)^2 / 2
   (the integral of (t - s) a(s) over [t_0, t]); the centre is p_0 + v max(t - t_s, 0). So
   the claim is |v (t - t_0) + D - v max(t - t_s, 0)| <= acc_radius(max(t - t_s, 0)): it holds
   for e = 0 and fails for any e != 0 (at t - t_0 = max(e, 0) the gap is |v| |e| against a
   radius of a_L e^2 / 2 at most): unlike the speed ball, a sample dated *earlier* than its
   true time is not conservative (the centre is extrapolated along v).
2. the event search: events.event_lipschitz_mps with an AccelBall must bound
   |d/dt f_k| <= V_F + max(v_L,max, |d/dt centre| + d/dt acc_radius) at every age up to the
   search's end (the acceleration ball's radius grows at a_L tau, not at v_L,max).

Either failing refutes (a safety premise of the separation argument, section 4 of
proofs/README.md). Speed-ball specs do not get this certificate.
"""

from __future__ import annotations

import math
import time

import sympy as sp
from ebca.model.automaton import Network
from ebca.model.spec import Spec

from .obligations import Certificate, _dating, _from_findings
from .rules_read import Finding

__all__ = ["accel_ball_sound", "dating_range_s"]


def _exact(expr):
    return sp.nsimplify(sp.sympify(expr), rational=True)


def dating_range_s(spec: Spec, net: Network) -> tuple[float, float, str]:
    """[lo, hi] of stamp - true send time over the model's dating rule (rules.data_time_s on
    symbols): for a reply (the request left ask_gap in [0, d] before the reply) and for data the
    leader sent on its own, every delay in [0, d], d the channel's worst delay (the estimator's
    tau_max for estimator specs). Returns (lo, hi, the stamps read)."""
    from types import SimpleNamespace

    from ebca.model.rules import data_time_s

    at_receipt = _dating(net)[0] == "receipt"
    worst = spec.network.tau_max_s if spec.network.estimator is not None else spec.network.worst_delay_s()
    t_send, delay, gap, tau = sp.symbols("t_send delay ask_gap tau_max")
    lo, hi, texts = math.inf, -math.inf, []
    for reply in (True, False):
        w = SimpleNamespace(spec=SimpleNamespace(network=SimpleNamespace(clock=spec.network.clock)),
                            asked_s={1: t_send - gap} if reply else {}, tau_max_s=lambda: tau)
        msg = SimpleNamespace(sent_s=t_send, payload={"reply_to": 1 if reply else None})
        err = sp.expand(sp.sympify(data_time_s(w, msg, t_send + delay, at_receipt)) - t_send)
        texts.append(f"{'reply' if reply else 'own'}: stamp - t_send = {err}")
        for d in (0.0, worst):  # linear in delay and ask_gap: the extremes are at the corners
            for g in ((0.0, worst) if reply else (0.0,)):
                val = float(err.subs({delay: d, gap: g, tau: spec.network.tau_max_s}))
                lo, hi = min(lo, val), max(hi, val)
    return lo, hi, "; ".join(texts)


def _containment(spec: Spec, lo: float, hi: float) -> Finding:
    from ebca.model.prediction import AccelBall

    from .induction import _for_all

    vx, vy, dx, dy = sp.symbols("vx vy Dx Dy", real=True)
    age_true = sp.Symbol("age_true", nonnegative=True)  # t - t_0
    # t_s - t_0; a number where the dating is exact (sympy then cancels the centre's drift)
    e = _exact(lo) if lo == hi else sp.Symbol("e", real=True)
    V, A = _exact(spec.leader_v_max_mps), _exact(spec.leader_a_max_mps2)
    ball = AccelBall(centre_m=None, sample_time_s=e, v_max_mps=V, velocity_mps=[vx, vy, 0],
                     a_max_mps2=A, radius0_m=0)
    age = sp.Max(age_true - e, 0)  # the code's max(t - t_s, 0)
    off = [sp.sympify(x) for x in ball.acc_centre_offset([age]).ravel()]
    rad = _exact(ball.acc_radius(age))
    gap2 = (vx * age_true + dx - off[0]) ** 2 + (vy * age_true + dy - off[1]) ** 2
    prem = [vx**2 + vy**2 <= V**2, dx**2 + dy**2 <= (A * age_true**2 / 2) ** 2,
            rad >= 0] + ([e >= _exact(lo), e <= _exact(hi)] if lo != hi else [])
    what = (f"a leader with |v| <= {spec.leader_v_max_mps:g} m/s, |a| <= {spec.leader_a_max_mps2:g} m/s^2 "
            f"is inside the acceleration ball for stamp - send time in [{lo:.4g}, {hi:.4g}] s")
    if lo != hi:
        # the witness first (z3's nlsat can stall on a spec's long rationals): the sample's
        # velocity at v_L,max, no acceleration, observed at t = max(t_0, t_s), the dating at an
        # end of its range; the code's own formulas evaluated there exactly
        for end in (lo, hi):
            if end == 0:
                continue
            at = {e: _exact(end), age_true: _exact(max(end, 0.0)), vx: V, vy: 0, dx: 0, dy: 0}
            excess = sp.nsimplify(gap2.subs(at) - rad.subs(at) ** 2)
            if excess > 0:
                return Finding(False, f"{what} fails (witness: the code's ball misses the leader by "
                               f"{float(sp.sqrt(gap2.subs(at)) - rad.subs(at)):.4g} m)",
                               {str(k): float(v) for k, v in at.items()})
    return _for_all(what, prem, gap2 <= rad**2,
                    f" (acc_radius = {rad}, centre offset = {off[:2]})")


def _search_bound() -> Finding:
    from ebca.model.events import event_lipschitz_mps
    from ebca.model.prediction import AccelBall

    from .induction import _for_all

    V, A, w, vf = sp.symbols("V A w V_F", nonnegative=True)
    ts = sp.Symbol("t_s")
    horizon, age = sp.Symbol("t_until", nonnegative=True), sp.Symbol("age", nonnegative=True)
    ball = AccelBall(centre_m=None, sample_time_s=ts, v_max_mps=V, velocity_mps=[w, 0, 0], a_max_mps2=A)
    lip = _exact(event_lipschitz_mps(vf, ball, ts + horizon))
    offset = ball.acc_centre_offset([age]).ravel()
    centre_speed = sp.sqrt(sum(sp.diff(sp.sympify(x), age) ** 2 for x in offset))
    growth = sp.diff(_exact(ball.acc_radius(age)), age)
    speed_growth = sp.diff(_exact(ball.speed_radius(age)), age)
    need = vf + sp.Max(speed_growth, centre_speed + growth)
    return _for_all("search Lipschitz bound L >= V_F + max(dr_speed/dt, |d centre/dt| + dr_acc/dt) for every "
                    "age <= t_until - t_s", [age <= horizon], sp.Ge(lip, need),
                    f" (L = {lip}, centre speed = {centre_speed}, dr_acc/dt = {growth})")


def _certificate_ball() -> Finding:
    """The e2 escape certificate (planner.plan_emergency) bounds the leader's progress along its
    unit direction d by r(d) + v_L,max (t - t0), r(d) = AccelBall.certificate_radius_m(p0, t0, d):
    sound if (q - c) . d <= r(d) for every q of the set at t0 (the leader is in it then and no
    faster than v_L,max after), and r(None), the direction-free value, bounds every r(d). Read on
    symbols from the model's own method and decided by z3 over the reals (2-D: the balls are
    symmetric about v_s, and d, q - c in the plane of v_s and d suffice)."""
    from ebca.model.prediction import AccelBall

    from .induction import _for_all

    V, A, w, r0, tau = sp.symbols("V A w r_0 tau", nonnegative=True)
    ts, qx, qy, dx, dy = sp.symbols("t_s q_x q_y d_x d_y")
    ball = AccelBall(centre_m=None, sample_time_s=ts, v_max_mps=V, velocity_mps=[w, 0, 0],
                     a_max_mps2=A, radius0_m=r0)
    along = _exact(ball.certificate_radius_m([0, 0, 0], ts + tau, [dx, dy, 0]))
    anyway = _exact(ball.certificate_radius_m([0, 0, 0], ts + tau))
    r_s, r_a = _exact(ball.speed_radius(tau)), _exact(ball.acc_radius(tau))
    off = [sp.sympify(x) for x in ball.acc_centre_offset([tau]).ravel()]
    ax, ay = qx - off[0], qy - off[1]
    in_set = [qx**2 + qy**2 <= r_s**2, ax**2 + ay**2 <= r_a**2, sp.Eq(dx**2 + dy**2, 1),
              # Cauchy-Schwarz for both offsets (true for all reals: Lagrange's identity), so that
              # nlsat need not find it; without it the query was "unknown" in some z3 states
              (qx * dx + qy * dy) ** 2 <= (qx**2 + qy**2) * (dx**2 + dy**2),
              (ax * dx + ay * dy) ** 2 <= (ax**2 + ay**2) * (dx**2 + dy**2)]
    proj = qx * dx + qy * dy
    return _for_all("escape certificate: (q - c) . d <= certificate_radius_m(d) <= "
                    "certificate_radius_m() for every q of the set and unit d", in_set,
                    sp.And(proj <= along, along <= anyway), f" (r(d) = {along}, r = {anyway})",
                    nonlinear=True)


def accel_ball_sound(spec: Spec, net: Network) -> Certificate:
    """The acceleration ball contains the leader for the dating used, and the event search's
    Lipschitz bound covers its growth (module docstring)."""
    t0 = time.perf_counter()
    lo, hi, stamps = dating_range_s(spec, net)
    findings = [_containment(spec, lo, hi), _search_bound(), _certificate_ball()]
    cert = _from_findings(
        "the accel_ball set contains the leader and its growth is searched", "accel_ball",
        [f"|v_L| <= v_L,max = {spec.leader_v_max_mps:g} m/s, |a_L| <= a_L = {spec.leader_a_max_mps2:g} m/s^2 "
         "(leader.a_max_mps2), position and velocity sampled exactly at the send time",
         f"stamp - send time in [{lo:.4g}, {hi:.4g}] s ({stamps}; clock {spec.network.clock})",
         "the ball's centre, radius and growth from model/prediction.AccelBall on symbols",
         "the e2 certificate's ball from AccelBall.certificate_radius_m on symbols"],
        "leader in B(p_s + v_s max(t - t_s, 0), acc_radius) for t >= t_0; L >= V_F + the set's growth",
        findings, t0, details={"dating_range_s": [lo, hi]})
    return cert
