"""Build the automaton network of a method from a spec: the paper's rules as edges.

Two methods, two edge sets (not if/else in a loop):

* ``earlier`` (Schwung & Lunze 2019a, compared in Section 5.5): the follower asks
  for data at each event time t_k (the crossing (3)) and assumes it is available
  at once; received data are taken to describe the time of receipt; no
  acknowledgements, no retransmissions, no e2 on missing data.
* ``proposed`` (this paper): the follower predicts all future event times, asks
  at t_c,1 = t_1 - 2 tau_max (4); the leader then sends on its own at
  t_c,k = t_k - tau_max (5); data are stamped with the leader's send time; ACKs,
  timeouts and retransmissions (5.3, 5.4); e2 when the data for t_k are missing at
  t_k (7, 5.3) with the escape of eqn (8).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .automaton import Automaton, Edge, Location, Network, sym
from .spec import Spec

__all__ = ["build_network", "FOLLOWER", "LEADER", "CHANNEL", "Factors", "SCHEDULING_ACTIONS",
           "method_parameters", "METHOD_KNOBS"]

FOLLOWER, LEADER, CHANNEL = "follower", "leader", "channel"

t = sym("t")
f_k, s_bar, e_bar = sym("f_k"), sym("s_bar"), sym("e_bar")
tau_max, lead = sym("tau_max"), sym("lead")
t_k, t_ck, t_req, t_sample = sym("t_k"), sym("t_ck"), sym("t_req"), sym("t_sample")
t_retry, t_poll, t_rejoin = sym("t_retry"), sym("t_poll"), sym("t_rejoin")
t_send, t_ack, t_deliver = sym("t_send"), sym("t_ack"), sym("t_deliver")
awaiting, has_plan = sym("awaiting"), sym("has_plan")
d_now, d_plan, changed, t_free = sym("d_now"), sym("d_plan"), sym("changed"), sym("t_free")
t_e0, dt_min, d_best = sym("t_e0"), sym("dt_min"), sym("d_best")
t_e1, dt_replan = sym("t_e1"), sym("dt_replan")
gain, dt_gain, t_check, dt_check = sym("gain"), sym("dt_gain"), sym("t_check"), sym("dt_check")
t_relax, dt_relax, tried = sym("t_relax"), sym("dt_relax"), sym("tried")
a_best, a_plan, t_due = sym("a_best"), sym("a_plan"), sym("t_due")
t_resume, dt_resume, t_resume_end = sym("t_resume"), sym("dt_resume"), sym("t_resume_end")
dt_resume_window = sym("dt_resume_window")
# A receipt that planned a relax candidate and installed none (the data edge) waits dt_relax
# before the next attempt; written as arithmetic on the 0/1 signal `tried` so that the reset is
# one polynomial term the provers read like any other (proofs/README 5, "Relax").
RELAX_BACKOFF = (("t_relax", (1 - tried) * t_relax + tried * (t + dt_relax)),)

TRACKING = ("init", "nominal", "evasive")
lead_request, lead_send = sym("lead_request"), sym("lead_send")

# Actions that compute a schedule of events: the edges carrying them state the leads of
# (4) and (5) as resets (lead_request, lead_send), which the schedule action reads.
SCHEDULING_ACTIONS = ("schedule", "schedule_if_changed", "advance_event")


@dataclass(frozen=True)
class Factors:
    """The method's timing factors as sympy expressions, written once here and placed in the
    edges (guards and resets); the rules and the proofs read them back from the edges."""

    request_lead: sp.Expr  # eqn (4): t_c,1 = t_1 - request_lead
    send_lead: sp.Expr  # eqn (5): t_c,k = t_k - send_lead
    retry: sp.Expr  # 5.3: an unanswered request is sent again after this
    ack_timeout: sp.Expr  # 5.3: unacknowledged data are sent again after this
    # liveness (not in the paper): the request lead of a return from the escape, one retry
    # period more than (4)'s, so that one lost request or reply is retried before t_1
    # (proofs/README 5, "Liveness IX"); equal to request_lead when retry_room_tau = 0
    return_lead: sp.Expr = sp.Integer(0)

    @classmethod
    def from_parameters(cls, p: dict[str, float]) -> Factors:
        # the number as written, exactly (nsimplify would turn 0.7071067811865476 into sqrt(2)/2,
        # which is not the number given and which no linear solver reads)
        def exact(x: float) -> sp.Rational:
            return sp.Rational(repr(float(x)))

        return cls(request_lead=exact(p["request_lead_tau"]) * tau_max,
                   send_lead=exact(p["send_lead_tau"]) * tau_max,
                   retry=sp.Max(exact(p["retry_timeout_tau"]) * tau_max, dt_min),
                   return_lead=(exact(p["request_lead_tau"]) + exact(p["retry_room_tau"])) * tau_max,
                   ack_timeout=exact(p["ack_timeout_tau"]) * tau_max)

    @property
    def roomy(self) -> bool:
        """Whether returns from the escape get the longer request lead (retry_room_tau > 0)."""
        return bool(self.return_lead != self.request_lead)


def _leads(fx: Factors | None, actions: tuple[str, ...], lead: sp.Basic | None = None
           ) -> tuple[tuple[str, sp.Basic], ...]:
    if fx is None or not any(a in SCHEDULING_ACTIONS for a in actions):
        return ()
    return (("lead_request", fx.request_lead if lead is None else lead), ("lead_send", fx.send_lead))


def _edge(src: str, dst: str, label: str, guard: sp.Basic, trigger: str | None, *,
          fx: Factors | None = None, actions: tuple[str, ...] = (),
          resets: tuple[tuple[str, sp.Basic], ...] = (), lead: sp.Basic | None = None, **kw) -> Edge:
    """An edge; one that schedules events also carries the leads of (4), (5): its own request
    lead `lead` if given (a return from the escape: Factors.return_lead), else (4)'s. The
    schedule action reads the lead of the edge that fires (rules.a_schedule)."""
    return Edge(src, dst, label, guard, trigger, actions=actions,
                resets=resets + _leads(fx, actions, lead), **kw)


def _return_split(fx: Factors | None, need: sp.Basic) -> tuple[tuple[sp.Basic, sp.Basic | None], ...]:
    """The t_free conditions of a return from the escape and the request lead each schedules
    with: with room for a retry (t_free >= return_lead + dt_min: lead return_lead) and, where the
    first event is nearer, (4)'s lead (need <= t_free < return_lead + dt_min). Together the
    same condition t_free >= need as a single return (liveness, proofs/README 5, "Liveness
    VIII"; one return with (4)'s lead if fx gives no room)."""
    if fx is None or not fx.roomy:
        return ((t_free >= need, None),)
    room = fx.return_lead + dt_min
    return ((t_free >= room, fx.return_lead), (sp.And(t_free >= need, t_free < room), None))


def _follower_locations() -> tuple[Location, ...]:
    return (
        Location("init", "p_F = w_F0(t) (nominal path, no leader plan yet)", sp.true,
                 "waiting for the leader's initial data"),
        Location("nominal", "p_F = w_F(t) (nominal path)", sp.true, "on the original path"),
        Location("evasive", "p_F = w_F(t) (evasive plan, C^4)", t <= t_rejoin,
                 "evasive plan from e1; back on the nominal path at t_rejoin"),
        Location("emergency", "p_F = flee(t): full-speed escape from the set centre", sp.true,
                 "e2: escape until fresh data allow a plan with a timely next event"),
    )


def _data_edges(sources: tuple[str, ...], proposed: bool, acks: bool = True,
                fx: Factors | None = None, take: str = "take_data") -> list[Edge]:
    """Receipt of leader data in a tracking location: (7) before (6), else accept.

    `take` dates the data: "take_data" grows the set from the leader's send stamp,
    "take_data_at_receipt" from the time of receipt (the earlier method; unsound)."""
    extra = ("acknowledge",) if proposed and acks else ()
    sched = ("schedule",) if proposed else ()
    sched_changed = ("schedule_if_changed",) if proposed else ()
    edges = []
    conflict = sp.And(changed > 0, d_plan <= s_bar + 2 * e_bar)
    may_replan = t >= t_e1 + dt_replan  # minimum spacing of replans: no chattering
    for src in sources:
        edges += [
            _edge(src, "emergency", "e2",
                  sp.Or(d_now <= s_bar + e_bar, sp.And(conflict, d_best <= s_bar + e_bar, may_replan)),
                  "?data", fx=fx,
                  actions=(take, "plan_emergency") + extra, priority=1,
                  resets=_resume_arm(proposed),
                  paper="eqn (7): collision threatens immediately (or no evasive plan keeps "
                        "s_bar + e_bar)"),
            _edge(src, "evasive", "e1",
                  sp.And(d_now > s_bar + e_bar, conflict, d_best > s_bar + e_bar, may_replan),
                  "?data", fx=fx, actions=(take, "plan_evasive") + sched + extra, priority=2,
                  resets=(("t_e1", t),) + _check_reset(proposed),
                  paper="eqn (6): future conflict, plan an evasive trajectory"),
            _edge(src, src if src != "init" else "nominal", "data",
                  sp.And(d_now > s_bar + e_bar,
                         sp.Or(changed <= 0, d_plan > s_bar + 2 * e_bar, sp.Not(may_replan))),
                  "?data", fx=fx, actions=(take,) + sched_changed + extra, priority=3,
                  resets=RELAX_BACKOFF, paper="Fig. 7: data received, no conflict"),
        ]
    return edges


def _check_reset(proposed: bool) -> tuple[tuple[str, sp.Basic], ...]:
    """An evasive plan installed (proposed method): the follower asks for fresh data every
    dt_check while it flies it (_relax_edges), so it learns when the conflict is gone."""
    return (("t_check", t + dt_check),) if proposed else ()


def _resume_arm(proposed: bool, fx: Factors | None = None) -> tuple[tuple[str, sp.Basic], ...]:
    """An escape entered (or data taken while escaping, which tried a return): the timed return
    (_resume_edges) tries again dt_resume later, and on until dt_resume_window from now (proposed
    method). An e2 that sends a NACK (fx given) waits at least the retry period first: the reply is
    due by then, and a return on its fresh data has the smaller set (a try before it planned on the
    grown set, with first events sooner: more events, more e2s on a lossy channel)."""
    if not proposed:
        return ()
    first = dt_resume if fx is None else sp.Max(dt_resume, fx.retry)
    return (("t_resume", t + first), ("t_resume_end", t + first + dt_resume_window))


def _resume_edges(fx: Factors, need: sp.Basic) -> list[Edge]:
    """Liveness (issue 13; not in the paper): a time-triggered return while escaping.

    The rules plan a return only at a receipt, so an escape whose receipt came while every
    hand-over was beyond a_F,max (the velocity ramp) waited for the next receipt, by when the plan
    it had interrupted was out of reach (proofs/README 5, "Liveness VI"). Every dt_resume, up to
    dt_resume_window after the e2 or the last receipt while escaping, the follower evaluates the
    return's own signals on the data it holds, the set grown to now (it only grows, so it still
    holds the leader): the return's guard, unchanged, installs the candidate exactly as at a
    receipt (e1 of 5.3, with the schedule of (2)-(5)); otherwise the escape goes on and the timer
    is re-armed. The two guards split the same timer window on the return's condition, so one of
    them fires (the simulator evaluates such signal-reading timed edges as a group)."""
    window = sp.And(t >= t_resume, t <= t_resume_end)
    ok = sp.And(d_now > s_bar + e_bar, t_free >= need, d_best > s_bar + e_bar)
    return [
        _edge("emergency", "evasive", "e1",
              sp.And(window, d_now > s_bar + e_bar, free, d_best > s_bar + e_bar), None, fx=fx,
              actions=("plan_return", "schedule"), priority=1, lead=lead,
              resets=(("t_e1", t),) + _check_reset(True),
              paper="liveness (not in the paper): time-triggered return, the return's guard (5.3) on "
                    "the data at hand" + _ROOM_NOTE * (lead is not None))
        for free, lead in _return_split(fx, need)
    ] + [
        Edge("emergency", "emergency", "resume_wait", sp.And(window, sp.Not(ok)), None,
             priority=2, resets=(("t_resume", t + dt_resume),),
             paper="liveness (not in the paper): no return yet, try again dt_resume later"),
    ]


# the relax compares two clearances of different origin (the planner's grid, the conflict test's
# search): a candidate this much below the plan flown counts as no closer (safety rests on
# d_best > s_bar + e_bar alone)
RELAX_CLEARANCE_TOL_M = 0.01


def _relax_clear() -> sp.Basic:
    """The relax's clearance condition on the candidate: what e1 asks (d_best > s_bar + e_bar),
    and either the full e1 clearance, or no less than the plan flown keeps (d_best >= d_plan), or
    the on-time tier: the candidate arrives by the deadline t_due and the plan flown does not.
    The second lets a late plan whose clearance is below s_bar + 2 e_bar because the leader is
    near now (a return from the escape beside the leader, paper-1-quad) be replaced by one that
    arrives earlier with the same clearance; the third is the planner's own order (_plan_key's
    tier 2: on time with more than s_bar + e_bar beats late and fully clear), so a plan the rules
    would install at an e1 is not refused at a relax (switch 119). Each candidate is certified as
    any e1 plan, d_best > s_bar + e_bar (proofs/README 5, "Relax")."""
    on_time = sp.And(a_best <= t_due, a_plan > t_due)
    return sp.And(d_best > s_bar + e_bar,
                  sp.Or(d_best > s_bar + 2 * e_bar, d_best + RELAX_CLEARANCE_TOL_M >= d_plan, on_time))


def _relax_edges(fx: Factors, acks: bool, take: str) -> list[Edge]:
    """Liveness (issue 13; not in the paper): leave a detour or delay that is no longer needed.

    * check: while an evasive plan is flown, a request every dt_check. Without it a follower
      whose detour lies far from the prediction set has no event, never hears that the leader
      went elsewhere, and flies the stale detour to the end (proofs/README 5, "Relax"). It
      carries the leader's send times still due (the events' data are unaffected), is not
      retried (the next check follows) and keeps clear of a scheduled request (4).
    * relax: data with no conflict (the e1 and e2 guards fail) and a candidate plan that keeps
      the full e1 clearance s_bar + 2 e_bar against the leader plan, reaches the destination at
      least dt_gain earlier than the plan flown, and leaves time for (4) before its first event
      (t_free, as for a return from the escape): install it. Priority 2 as e1, whose guard
      (a conflict) it excludes; the data edge (3) takes the rest.
    """
    ack = ("acknowledge",) if acks else ()
    need = fx.request_lead + dt_min
    edges = []
    # evasive: a detour flown; nominal: a late re-timing (or a return plan) that took the rejoin
    # edge onto the path is still late. In both the check keeps asking (a_send_check sends only
    # while the plan flown is late) and a faster certified plan is installed as an e1 plan.
    for src, flown, gone in (("evasive", "a detour is flown", "the conflict is gone"),
                             ("nominal", "a late plan is flown on the path", "a late plan on the path")):
        edges += [
            Edge(src, src, "check",
                 sp.And(t >= t_check, awaiting <= 0, t <= t_req - need), None,
                 actions=("send_check",), sends=("request",), resets=(("t_check", t + dt_check),),
                 priority=7, paper=f"liveness (not in the paper): ask for fresh data while {flown} "
                                   "(not within (4)'s lead of a scheduled request)"),
        ] + [
            _edge(src, "evasive", "relax", _relax_guard(free), "?data", fx=fx,
                  actions=(take, "plan_relax", "schedule") + ack, priority=2, lead=lead,
                  resets=(("t_e1", t), ("t_check", t + dt_check)),
                  paper=f"liveness (not in the paper): {gone}, a faster certified plan"
                        + _ROOM_NOTE * (lead is not None))
            for free, lead in _return_split(fx, need)
        ]
    return edges


def _relax_guard(free: sp.Basic) -> sp.Basic:
    """A relax's guard: data with no conflict (the e1 and e2 guards fail), a candidate that keeps
    the relax clearance, arrives dt_gain earlier, whose first event satisfies `free` (t_free at
    least (4)'s lead + dt_min; split by _return_split on the room for a retry), no sooner than
    dt_replan after the last replanning and dt_relax after the last attempt."""
    no_conflict = sp.Or(changed <= 0, d_plan > s_bar + 2 * e_bar)
    return sp.And(d_now > s_bar + e_bar, no_conflict, _relax_clear(), gain >= dt_gain, t >= t_relax,
                  free, t >= t_e1 + dt_replan)


def _relax_edges_earlier(take: str) -> list[Edge]:
    """The relax of _relax_edges for the earlier method (liveness, not in either paper): its data
    come at the events it asks at (eqn (3)), so no check request is added; data without a
    conflict and a candidate with the full e1 clearance that arrives dt_gain earlier than the
    late plan flown (on a detour or back on the path) install the candidate, as its e1 does
    (no schedule: the earlier method has none; t_free >= spacing as its return asks)."""
    return [Edge(src, "evasive", "relax", _relax_guard(t_free >= dt_min), "?data",
                 actions=(take, "plan_relax"), priority=2, resets=(("t_e1", t),),
                 paper="liveness (not in the paper): a late plan, a faster certified plan")
            for src in ("evasive", "nominal")]


_ROOM_NOTE = "; liveness (not in the paper): request lead with room for one retry"


def _return_edges(proposed: bool, acks: bool = True, fx: Factors | None = None,
                  take: str = "take_data", retry: sp.Basic | None = None) -> list[Edge]:
    """From the escape back to a plan: only one whose first event leaves time for (4)."""
    sched = ("schedule",) if proposed else ()
    ack = ("acknowledge",) if proposed and acks else ()
    need = (fx.request_lead if fx is not None and proposed else 0) + dt_min
    poll_resets = (("t_retry", t + retry),) if retry is not None else ()
    return [
        _edge("emergency", "evasive", "e1",
              sp.And(d_now > s_bar + e_bar, free, d_best > s_bar + e_bar), "?data", fx=fx,
              actions=(take, "plan_return") + sched + ack, priority=1, lead=lead,
              resets=(("t_e1", t),) + _check_reset(proposed),
              paper="5.3: data after the loss, an evasive plan with a timely next event"
                    + _ROOM_NOTE * (lead is not None))
        for free, lead in _return_split(fx if proposed else None, need)
    ] + [
        Edge("emergency", "emergency", "data",
             sp.Or(d_now <= s_bar + e_bar, t_free < need, d_best <= s_bar + e_bar), "?data",
             actions=(take, "replan_emergency") + ack, priority=2, resets=_resume_arm(proposed),
             paper="5.3: keep escaping (re-aimed with the new data where provably safe)"),
        Edge("emergency", "emergency", "poll", t >= t_poll, None, actions=("poll",),
             sends=("request",), priority=5, resets=poll_resets,
             paper="5.3: ask again while no plan is accepted"),
    ] + (_resume_edges(fx, need) if proposed and fx is not None else [])


def _follower_proposed(acks: bool, fx: Factors, escape: bool = True, take: str = "take_data"
                       ) -> Automaton:
    retry = (("t_retry", t + fx.retry),)
    edges = [
        Edge(src, src, "request", sp.And(t >= t_req, awaiting <= 0), None,
             actions=("send_request",), sends=("request",), resets=retry,
             priority=0, paper="eqn (4): request at t_c,1 = t_1 - 2 tau_max, extended request (2)")
        for src in TRACKING
    ]
    edges += [
        _edge(src, src, "e0", sp.And(t >= t_k, t_sample >= t_ck), None, fx=fx,
              actions=("advance_event",), priority=3, paper="5.2: event t_k with the data at hand")
        for src in ("nominal", "evasive")
    ]
    edges += [] if not escape else [
        _edge(src, "emergency", "e2", sp.And(t >= t_k, t_sample < t_ck), None, fx=fx,
              actions=("advance_event", "plan_emergency", "nack"), sends=("nack",), priority=1,
              resets=_resume_arm(True, fx), paper="5.3 / Alg. 1 (5): data for t_k missing at t_k")
        for src in ("nominal", "evasive")
    ]
    edges += [] if not escape else [
        Edge(src, "emergency", "e2", f_k <= 0, None, actions=("plan_emergency", "nack"), sends=("nack",),
             priority=2, resets=_resume_arm(True, fx),
             paper="eqn (3) crossing with stale data (safety net)")
        for src in TRACKING
    ]
    edges += [
        Edge(src, src, "retransmit", sp.And(awaiting > 0, t >= t_retry), None,
             actions=("resend_request",), sends=("request",), resets=retry, priority=6,
             paper="5.3: unanswered request sent again after 2 tau_max")
        for src in TRACKING + ("emergency",)
    ]
    edges += _data_edges(TRACKING, proposed=True, acks=acks, fx=fx, take=take)
    edges += _return_edges(proposed=True, acks=acks, fx=fx, take=take, retry=fx.retry)
    edges += _relax_edges(fx, acks, take)
    edges.append(Edge("evasive", "nominal", "rejoin", t >= t_rejoin, None, priority=9,
                      paper="back on the original path"))
    return Automaton(
        FOLLOWER, _follower_locations(), tuple(edges), "init",
        variables=("t_k", "t_ck", "t_req", "t_sample", "t_retry", "t_poll", "t_rejoin", "awaiting",
                   "has_plan", "t_check", "t_resume", "t_resume_end"),
        description="event-based collision avoidance unit A_F (proposed method)",
    )


def _follower_earlier(fx: Factors, take: str = "take_data_at_receipt") -> Automaton:
    edges = [
        Edge("init", "init", "request", t >= t_req, None, actions=("send_request",), sends=("request",),
             priority=4, paper="t = 0: initial request")
    ]
    edges += [
        Edge(src, src, "e0", sp.And(f_k <= 0, has_plan > 0, t >= t_e0 + dt_min), None,
             actions=("send_request", "assume_on_track"), sends=("request",), resets=(("t_e0", t),),
             priority=2,
             paper="eqn (3): event, data assumed available at once (earlier method)")
        for src in ("nominal", "evasive")
    ]
    edges += _data_edges(TRACKING, proposed=False, take=take)
    edges += _return_edges(proposed=False, take=take, retry=fx.retry)
    edges += _relax_edges_earlier(take)
    edges.append(Edge("evasive", "nominal", "rejoin", t >= t_rejoin, None, priority=9,
                      paper="back on the original path"))
    return Automaton(
        FOLLOWER, _follower_locations(), tuple(edges), "init",
        variables=("t_req", "t_sample", "t_poll", "t_rejoin", "has_plan"),
        description="collision avoidance unit of Schwung & Lunze (2019a), no network handling",
    )


def _leader_proposed(acks: bool, fx: Factors) -> Automaton:
    """With ACKs (Fig. 7) the leader resends unacknowledged data after 2 tau_max; without
    (network.recovery = "nack") it resends only when the follower reports missing data."""
    target = "await_ack" if acks else "idle"
    locs = (
        Location("idle", "p_L = leader motion (not controlled by ebca)", sp.true,
                 "no data unconfirmed"),
    )
    if acks:
        locs += (Location("await_ack", "p_L = leader motion", t <= t_ack,
                          "data sent, waiting for the ACK"),)
    resets = (("t_ack", t + fx.ack_timeout),) if acks else ()
    edges = [
        Edge("idle", "idle", "reply", sp.true, "?request", actions=("store_schedule", "send_data"),
             sends=("data",), priority=1, paper="Fig. 7: answer a request at once"),
        Edge("idle", target, "send", t >= t_send, None, actions=("send_data", "advance_send"),
             sends=("data",), resets=resets, priority=0,
             paper="eqn (5): send on its own at t_c,k = t_k - tau_max"),
        Edge("idle", "idle", "reply", sp.true, "?nack", actions=("resend_data",), sends=("data",),
             priority=1, paper="Alg. 1 (5): the follower reports missing data"),
    ]
    if acks:
        edges += [
            Edge("await_ack", "await_ack", "reply", sp.true, "?request",
                 actions=("store_schedule", "send_data"), sends=("data",), priority=1,
                 paper="Fig. 7: answer a request at once"),
            Edge("await_ack", "await_ack", "send", t >= t_send, None,
                 actions=("send_data", "advance_send"), sends=("data",), resets=resets,
                 priority=0, paper="eqn (5)"),
            Edge("await_ack", "idle", "ack", sp.true, "?ack", actions=("take_ack",), priority=1,
                 paper="Fig. 7: acknowledgement received"),
            Edge("await_ack", "await_ack", "retransmit", t >= t_ack, None,
                 actions=("resend_data",), sends=("data",), resets=resets, priority=3,
                 paper="5.3: no ACK within 2 tau_max, send again"),
            Edge("await_ack", "await_ack", "retransmit", sp.true, "?nack",
                 actions=("resend_data",), sends=("data",), resets=resets, priority=1,
                 paper="Alg. 1 (5): the follower reports missing data"),
        ]
    return Automaton(LEADER, locs, tuple(edges), "idle", variables=("t_send", "t_ack"),
                     description="trajectory planning unit T_L: answers and sends data (proposed)")


def _leader_earlier() -> Automaton:
    locs = (Location("idle", "p_L = leader motion (not controlled by ebca)"),)
    edges = (
        Edge("idle", "idle", "reply", sp.true, "?request", actions=("send_data",), sends=("data",),
             priority=1, paper="answer each request"),
    )
    return Automaton(LEADER, locs, edges, "idle", description="leader unit T_L (earlier method)")


def _channel() -> Automaton:
    locs = (Location("carrying", "messages in flight wait for their delivery time", sp.true,
                     "delays and losses from the channel model"),)
    edges = (
        Edge("carrying", "carrying", "accept", sp.true, "?send", actions=("draw_fate",), priority=0,
             paper="Assumptions 2, 3: delay <= tau_max, at most delta_max consecutive losses"),
        Edge("carrying", "carrying", "deliver", t >= t_deliver, None, actions=("deliver_next",),
             sends=("data", "request", "ack", "nack"), priority=0, paper="Section 3"),
    )
    return Automaton(CHANNEL, locs, edges, "carrying", variables=("t_deliver",),
                     description="communication network: carries each message or loses it")


# The knobs `--set NAME=VALUE` may change (each becomes edges, guards or resets).
METHOD_KNOBS = ("request_lead_tau", "send_lead_tau", "stamp_at_send", "ack_timeout_tau",
                "retry_timeout_tau", "escape_on_missing_data", "retry_room_tau")


def method_parameters(spec: Spec) -> dict[str, float]:
    """The builder's knobs: the spec's numbers and the method's factors (`--set NAME=VALUE`
    overrides one: a mutation). Only build_network reads them; everything else reads the
    edges they become."""
    return {
        "s_bar": spec.s_bar_m,
        "e_bar": spec.e_bar_m,
        "tau_max": spec.network.tau_max_s,
        "v_L_max": spec.leader_v_max_mps,
        "v_F_max": spec.follower_v_max_mps,
        "a_F_max": spec.follower_a_max_mps2,
        "delta_max": float(spec.network.delta_max),
        "request_lead_tau": 2.0,  # eqn (4): t_c,1 = t_1 - 2 tau_max
        "send_lead_tau": 1.0,  # eqn (5): t_c,k = t_k - tau_max
        "stamp_at_send": 1.0 if spec.method == "proposed" else 0.0,  # set grown from send time
        "ack_timeout_tau": 2.0,  # 5.3: resend after 2 tau_max without ACK
        "retry_timeout_tau": 2.0,  # 5.3: request sent again after 2 tau_max without reply
        "escape_on_missing_data": 1.0 if spec.method == "proposed" else 0.0,
        # liveness (not in the paper): a return from the escape (or a relax) whose first event
        # leaves room requests its data this much earlier than (4); 2 = one retry of 5.3's
        # 2 tau_max. 0 (the default): (4)'s lead on every edge, the automaton as before. Measured
        # on 1,200 bench cases: e2 -16 %, arrivals unchanged (proofs/README 5, "Liveness IX")
        "retry_room_tau": 0.0,
    }


def build_network(spec: Spec, overrides: dict[str, float] | None = None) -> Network:
    """The automaton network for the spec's method, with the spec's parameters.

    Unknown override names are an error (a typo must not pass as a verified mutation)."""
    params = method_parameters(spec)
    unknown = sorted(set(overrides or {}) - set(METHOD_KNOBS))
    if unknown:
        from .spec import SpecError

        raise SpecError("--set", unknown[0], f"a known method parameter (known: {', '.join(METHOD_KNOBS)}; "
                        "the spec's own numbers are changed in the spec)", unknown[0])
    # (recovery mode is structural: it selects edges, it is not a guard parameter)
    params.update(overrides or {})
    fx = Factors.from_parameters(params)
    take = "take_data" if params["stamp_at_send"] > 0 else "take_data_at_receipt"
    if spec.method == "proposed":
        acks = spec.network.recovery == "ack"
        follower = _follower_proposed(acks, fx, escape=params["escape_on_missing_data"] > 0, take=take)
        automata = (follower, _leader_proposed(acks, fx), _channel())
    else:
        automata = (_follower_earlier(fx, take=take), _leader_earlier(), _channel())
    return Network(spec.method, automata, params)
