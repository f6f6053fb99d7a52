"""Hypothesis strategies: random admissible scenarios (within the paper's assumptions).

Admissible means: Assumption 1 (v_L,max <= v_F,max), delays <= tau_max (Assumption 2),
at most delta_max consecutive random losses (Assumption 3, enforced by the channel),
and a threshold that satisfies the escape lemma: e_bar >= C(v_L, v_F, a_F) + margin.
"""

from __future__ import annotations

import math

from ebca.model.planner import escape_closure_m
from ebca.model.spec import Spec, parse_spec
from hypothesis import strategies as st


@st.composite
def admissible_specs(draw, method: str = "proposed", lossy: bool = True) -> Spec:
    ang = draw(st.floats(0, 2 * math.pi))
    length = draw(st.floats(3.0, 7.0))
    cruise = draw(st.floats(0.3, 0.7))
    vl = draw(st.floats(0.3, 0.9))
    vf = draw(st.floats(max(vl, 0.8), 1.4))
    af = draw(st.floats(8.0, 15.0))
    s_bar = draw(st.floats(0.3, 0.8))
    e_bar = escape_closure_m(vl, vf, af) + draw(st.floats(0.05, 0.4))
    start = [0.0, 0.0, 1.0]
    dest = [length * math.cos(ang), length * math.sin(ang), 1.0]
    # leader starts off to one side of the follower's path and crosses it
    along = draw(st.floats(0.3, 0.8)) * length
    side = draw(st.sampled_from([-1.0, 1.0])) * draw(st.floats(2.5, 5.0))
    nx, ny = -math.sin(ang), math.cos(ang)
    lx = along * math.cos(ang) + side * nx
    ly = along * math.sin(ang) + side * ny
    sgn = 1.0 if side > 0 else -1.0
    while math.hypot(lx, ly) < s_bar + e_bar + 1.0:  # pushed further out on its own side
        lx, ly = lx + sgn * nx, ly + sgn * ny
    heading = math.degrees(math.atan2(-side * ny, -side * nx)) + draw(st.floats(-50, 50))
    policy = draw(st.sampled_from(["plan", "switch", "pursuit"]))
    tau_c = draw(st.floats(0.0, 0.09))
    rate = draw(st.floats(2.0e4, 1.0e5))
    jitter = draw(st.floats(0.0, 0.04))
    tau_max = tau_c + 2400 / rate + jitter + draw(st.floats(0.0, 0.05))
    d = {
        "scenario": {"name": "generated", "method": method,
                     "horizon_s": length / cruise + 3.0},
        "safety": {"s_bar_m": s_bar, "e_bar_m": e_bar},
        "follower": {"start_m": start, "destination_m": dest, "cruise_speed_mps": cruise,
                     "v_max_mps": vf, "a_max_mps2": af},
        "leader": {"start_m": [lx, ly, 1.0], "v_max_mps": vl,
                   "plan": {"heading_deg": heading,
                            "speed_mps": vl * draw(st.floats(0.3, 1.0))}},
        "network": {"tau_c_s": tau_c, "rate_bps": rate, "tau_max_s": tau_max,
                    "jitter_s": jitter, "delta_max": draw(st.integers(1, 2)),
                    "loss_probability": draw(st.floats(0.0, 0.35)) if lossy else 0.0,
                    "seed": draw(st.integers(0, 10_000))},
    }
    if policy == "switch":
        d["leader"]["actual"] = {"policy": "switch", "switch_time_s": draw(st.floats(0.0, 4.0)),
                                 "heading_deg": draw(st.floats(0, 360)),
                                 "speed_mps": vl * draw(st.floats(0.3, 1.0))}
    elif policy == "pursuit":
        d["leader"]["actual"] = {"policy": "pursuit", "switch_time_s": draw(st.floats(0.0, 4.0))}
    return parse_spec(d, "generated")
