"""The spec's assumptions as obligations: each group of model.spec.assumption_checks becomes a
certificate with a verdict and a signed margin, so a spec loaded with
`allow_assumption_violations = true` is refuted by `ebca check`, naming what it breaks."""

from __future__ import annotations

import math
import time

from ebca.model.spec import Spec, assumption_checks, channel_loss_run_bound

from .obligations import Certificate

__all__ = ["assumption_certificates"]

_TITLES = {
    "leader_speed": "the leader's speed within v_L,max (Assumption 1)",
    "leader_accel": "the leader's acceleration within a_L,max (accel_ball)",
    "follower_limits": "the follower's own plans within v_F,max, a_F,max",
    "initial_state": "initial state outside s_bar + e_bar",
    "channel": "the channel within tau_max and delta_max (Assumptions 2, 3)",
}


def _channel_losses(spec: Spec) -> list:
    from ebca.model.spec import AssumptionCheck

    if spec.method != "proposed":
        return []
    net = spec.network
    out = []
    for direction in ("LF", "FL"):
        run = channel_loss_run_bound(net, direction)
        out.append(AssumptionCheck(
            "channel", "network.delta_max", f"Assumption 3 (at most delta_max consecutive losses, "
            f"{direction})", f">= {run:g} (the spec's loss rules and random losses)", net.delta_max,
            net.delta_max - run, "losses"))
    return out


def assumption_certificates(spec: Spec) -> list[Certificate]:
    checks = assumption_checks(spec) + _channel_losses(spec)
    certs = []
    for group, title in _TITLES.items():
        t0 = time.perf_counter()
        mine = [c for c in checks if c.group == group]
        if not mine:
            continue
        bad = [c for c in mine if not c.holds]
        worst = min(mine, key=lambda c: c.margin)
        premises = [f"{c.key} = {c.found} ({c.assumption}; expected {c.expected}; margin "
                    f"{c.margin:+.4g} {c.unit})" for c in mine]
        cex = {c.key: float(c.found) for c in bad if isinstance(c.found, int | float)
               and not isinstance(c.found, bool)} or None
        certs.append(Certificate(
            group, title, premises, "every check holds on the spec's numbers",
            "refuted" if bad else "proved", "numeric", time.perf_counter() - t0,
            margin=worst.margin if math.isfinite(worst.margin) else -1e308 if worst.margin < 0 else None,
            margin_unit=worst.unit, counterexample=cex, kind="assumption",
            details={"broken": [f"{c.key}: {c.assumption}" for c in bad],
                     "allowed_by_spec": spec.allow_assumption_violations}))
    return certs
