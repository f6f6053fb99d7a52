"""What the automaton's named actions and signals do: the method's numeric side.

The automaton (model/protocol.py) says *when* (guards) and *which* (action
names); this module says *how*, on the simulation's state. Every action reads
and writes only the `World`; nothing here decides which edge fires.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .automaton import Network
from .channel import Channel, Message
from .events import Schedule, conflict_e1, imminent_e2, next_event_time, predict_schedule
from .leader import LeaderMotion
from .planner import (
    Plan,
    PlannerLimits,
    arrival_s,
    flee_ramp_time_s,
    lookahead_end_s,
    on_time_deadline_s,
    plan_emergency,
    plan_evasive,
)
from .prediction import AccelBall, PredictionSet, SpeedBall
from .spec import Spec, escape_dip_m
from .trajectory import Piecewise, StraightWithStop, Trajectory
from .vehicle import (
    effective_tracking_error_m,
    escape_tracking_error_m,
    flown_escape_tracking_error_m,
    monitor_tracking_error_m,
)

if TYPE_CHECKING:  # the estimator (filterpy, scipy.stats) is imported only where it is used
    from .estimator import NetworkEstimator

__all__ = ["World", "ACTIONS", "PRE_GUARD_ACTIONS", "receipt_signals", "build_world"]

INF = float("inf")
# A request carries at most this many future times; the schedule is extended when used up.
SCHEDULE_MAX_EVENTS = 25
# Liveness (protocol._relax_edges, proofs/README 5 "Relax"): while an evasive plan is flown
# the follower asks for data this often, and replans without a conflict only for an arrival
# at least this much earlier (smaller gains are not worth a new hand-over).
RELAX_CHECK_PERIOD_S = 1.0
RELAX_MIN_GAIN_S = 0.25
RELAX_RETRY_S = 0.5  # least spacing of relax attempts (protocol.RELAX_BACKOFF)
# Liveness (protocol._resume_edges, proofs/README 5 "Liveness VI"): while escaping, a return is
# tried this often between receipts, up to RESUME_WINDOW_S after the e2 or the last receipt (later
# the grown set leaves no first event far enough away, and each try is a planner call).
RESUME_RETRY_S = 0.1
RESUME_WINDOW_S = 1.0


@dataclass
class FollowerState:
    nominal: Trajectory
    plan: Plan
    executed: Piecewise
    pset: PredictionSet
    leader_plan: Trajectory | None = None
    leader_plan_id: int | None = None
    schedule: Schedule | None = None
    schedule_index: int = 0
    version: int = 0  # bumped whenever the plan or the set changes
    candidate: Plan | None = None  # return plan evaluated at a receipt
    interrupted: Plan | None = None  # the plan the running escape interrupted (e2), else None
    last_changed: bool = False
    mode_history: list[tuple[float, str]] = field(default_factory=list)
    pset_history: list[tuple[float, PredictionSet]] = field(default_factory=list)

    def set_pset(self, t: float, pset: PredictionSet) -> None:
        self.pset = pset
        self.pset_history.append((t, pset))
        self.version += 1


@dataclass
class LeaderState:
    motion: LeaderMotion
    send_times: list[float] = field(default_factory=list)
    data_seq: int = 0


@dataclass
class World:
    spec: Spec
    limits: PlannerLimits
    follower: FollowerState
    leader: LeaderState
    channel: Channel
    vars: dict[str, float]
    in_flight: list[tuple[float, int, Message]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    messages_sent: dict[str, int] = field(default_factory=dict)
    fates: list[tuple[bool, float]] = field(default_factory=list)
    loss_runs: dict[str, int] = field(default_factory=lambda: {"FL": 0, "LF": 0})
    max_loss_run: int = 0
    seq: int = 0
    current_msg: Message | None = None
    last_request_seq: int = -1
    params: dict[str, float] = field(default_factory=dict)  # the network's method parameters
    estimator: NetworkEstimator | None = None
    asked_s: dict[int, float] = field(default_factory=dict)  # request/NACK seq -> send time
    late_deliveries: int = 0  # delivered later than the tau_max in force when sent (Assumption 2)
    outbox: list[Message] = field(default_factory=list)
    # Where the follower really is (ENU, m) at time t: a vehicle model or an autopilot's
    # report. None: the vehicle tracks its reference exactly (point mass). Queried only at
    # the current time or earlier, so a causal source (integrated or streamed) suffices.
    follower_measured: Callable[[float], np.ndarray] | None = None
    # (position, velocity, acceleration) of the vehicle at t (a quadrotor): the e2 escape starts
    # there, and its certificate's tracking error depends on that acceleration
    follower_measured_state: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
    # (t, escape, window) -> the calm tracking error of that escape flown from the vehicle's true
    # state (a simulated quadrotor: QuadrotorVehicle.escape_error_m); None: not available
    follower_escape_error: Callable[[float, Any, float], float] | None = None
    # The method's timing factors, read from the automaton's resets (lead_request,
    # lead_send, t_retry - t), compiled once: the single source is the automaton.
    factors: dict[str, tuple[Callable[..., Any], tuple[str, ...]]] = field(default_factory=dict)
    # The follower's relax guards by source location (the disjunction of the location's relax
    # edges, split on the room for a retry), compiled once (relax_guards): the
    # receipt's pre-filter is the guard itself, evaluated with the candidate's signals at their
    # most permissive, so that the automaton stays the single source of its atoms.
    relax_guards: dict[str, tuple[Callable[..., Any], tuple[str, ...]]] = field(default_factory=dict)
    # The resets of the edge whose actions run now, evaluated (the simulator sets them before the
    # actions and clears them after): a_schedule takes the request and send leads of the edge
    # that fires (a return from the escape states a longer one, protocol._return_split).
    edge_resets: dict[str, float] = field(default_factory=dict)

    def factor_s(self, name: str) -> float:
        """A timing factor of the automaton (s), evaluated with the values in force now."""
        try:
            fn, names = self.factors[name]
        except KeyError:
            raise KeyError(f"the automaton states no {name!r} (no edge resets it)") from None
        return float(fn(*(self.vars[n] for n in names)))
    quadrotor: Any = None  # the follower's QuadrotorParams: every installed plan is checked
    # (world, t, plan) called by _install before a plan is put in force: the sweep's call contract
    # on an installed plan's claims (proofs/call_contracts.check_installed_plan); None: not checked
    plan_contract: Callable[..., None] | None = None
    contract_findings: list[str] = field(default_factory=list)  # what plan_contract found false

    def param(self, name: str, default: float) -> float:
        return float(self.params.get(name, default))

    def follower_position(self, t: float) -> np.ndarray:
        """The follower's true position (eqn 7, the leader's pursuit and the channel use it)."""
        if self.follower_measured is not None:
            return np.asarray(self.follower_measured(t), dtype=float)
        return self.follower.executed.position(t)

    def follower_positions(self, ts: np.ndarray) -> np.ndarray:
        """follower_position at many times (one vectorised query for the point mass)."""
        if self.follower_measured is not None:
            return np.array([self.follower_position(float(x)) for x in ts], dtype=float)
        return self.follower.executed.position(np.asarray(ts, dtype=float))

    @property
    def proposed(self) -> bool:
        return self.spec.method == "proposed"

    def log(self, t: float, kind: str, **details: Any) -> None:
        self.events.append({"t": float(t), "kind": kind, **details})

    def threshold_m(self) -> float:
        return self.spec.s_bar_m + self.spec.e_bar_m

    def retry_period_s(self) -> float:
        """The follower's retry period: the automaton's reset t_retry := t + (this)."""
        return self.factor_s("retry")

    def tau_max_s(self) -> float:
        """The delay bound in force: the estimator's current one, or the spec's constant."""
        return float(self.vars["tau_max"])

    def delta_max(self) -> float:
        """Consecutive losses bound in force (an integer, or inf while an outage is predicted)."""
        return float(self.vars.get("delta_max", self.spec.network.delta_max))


def _new_set(spec: Spec, centre: np.ndarray, t_s: float, velocity: np.ndarray) -> PredictionSet:
    if spec.prediction_set == "accel_ball":
        return AccelBall(centre, t_s, spec.leader_v_max_mps, np.asarray(velocity, float),
                         float(spec.leader_a_max_mps2))
    return SpeedBall(np.asarray(centre, float), float(t_s), spec.leader_v_max_mps)


_FACTOR_CACHE: dict[tuple[Any, bool], tuple[Callable[..., Any], tuple[str, ...]]] = {}


def timing_factors(network: Network) -> dict[str, tuple[Callable[..., Any], tuple[str, ...]]]:
    """Compile the follower's timing factors from its edges' resets (first edge that states
    each; the proofs check every edge that does)."""
    import sympy as sp

    from .automaton import sym
    from .protocol import FOLLOWER

    follower = network.automaton(FOLLOWER)
    t = sym("t")
    out = {}
    for name, var, minus_t in (("request_lead", "lead_request", False),
                               ("send_lead", "lead_send", False), ("retry", "t_retry", True)):
        found = follower.resets_of(var)
        if found:
            key = (found[0][1], minus_t)
            if key not in _FACTOR_CACHE:  # compiled once per process, shared by every run
                expr = sp.simplify(found[0][1] - t) if minus_t else found[0][1]
                names = tuple(sorted(s.name for s in expr.free_symbols))
                _FACTOR_CACHE[key] = (sp.lambdify([sym(n) for n in names], expr, modules="math"), names)
            out[name] = _FACTOR_CACHE[key]
    return out


_RELAX_CACHE: dict[Any, tuple[Callable[..., Any], tuple[str, ...]]] = {}


def relax_guards(network: Network) -> dict[str, tuple[Callable[..., Any], tuple[str, ...]]]:
    """The follower's relax guards (the ?data edges labelled "relax"), compiled, by source: one
    source's edges (protocol._return_split's pair) as their disjunction."""
    import sympy as sp

    from .automaton import sym
    from .protocol import FOLLOWER

    by_source: dict[str, list[Any]] = {}
    for e in network.automaton(FOLLOWER).edges:
        if e.label == "relax" and e.trigger == "?data":
            by_source.setdefault(e.source, []).append(e.guard)
    out = {}
    for src, guards in by_source.items():
        g = sp.Or(*guards)
        if g not in _RELAX_CACHE:
            names = tuple(sorted(x.name for x in g.free_symbols))
            _RELAX_CACHE[g] = (sp.lambdify([sym(n) for n in names], g, modules="math"), names)
        out[src] = _RELAX_CACHE[g]
    return out


def build_world(spec: Spec, channel: Channel, leader_motion_factory: Callable[..., LeaderMotion],
                params: dict[str, float] | None = None, network: Network | None = None) -> World:
    nominal = StraightWithStop(np.array(spec.follower_start_m), np.array(spec.follower_destination_m),
                               spec.follower_cruise_mps, spec.follower_brake_mps2)
    plan0 = Plan(nominal, "nominal", 0.0, np.nan, (0.0, 0.0, 0.0), 0.0, True)
    executed = Piecewise(nominal, 0.0)
    limits = PlannerLimits(
        v_max_mps=spec.follower_v_max_mps, a_max_mps2=spec.follower_a_max_mps2,
        a_evasive_mps2=spec.planner.evasive_accel_fraction * spec.follower_a_max_mps2,
        clearance_required_m=spec.s_bar_m + 2 * spec.e_bar_m, margin_m=spec.planner.clearance_margin_m,
        grid_dt_s=spec.planner.grid_dt_s, max_offset_m=spec.planner.max_offset_m,
        horizon_s=spec.horizon_s,
        z_min_m=-INF if spec.z_min_m is None else spec.z_min_m + spec.ground_margin_m + escape_dip_m(spec),
        box_min_m=spec.geofence_min_m, box_max_m=spec.geofence_max_m,
        clearance_least_m=spec.s_bar_m + spec.e_bar_m + spec.planner.clearance_margin_m,
    )
    holder: list[World] = []  # the pursuit leader chases the follower's true position

    def follower_at(t: float) -> np.ndarray:
        return holder[0].follower_position(t) if holder else executed.position(t)

    # The pursuit leader fetches the follower's positions in batches where this is offered.
    follower_at.batch = lambda ts: holder[0].follower_positions(ts) if holder else executed.position(ts)
    motion = leader_motion_factory(follower_at)
    # The leader's start is known to the follower at t = 0 (pre-shared), so the set
    # is defined from the outset and the first crossing is an ordinary event.
    pset = _new_set(spec, motion.position(0.0), 0.0, motion.velocity(0.0))
    fs = FollowerState(nominal, plan0, executed, pset, mode_history=[(0.0, "init")],
                       pset_history=[(0.0, pset)])
    variables = {
        "t_k": INF, "t_ck": -INF, "t_req": 0.0, "t_sample": 0.0, "t_retry": INF, "t_poll": INF,
        "t_rejoin": INF, "awaiting": 0.0, "has_plan": 0.0, "t_send": INF, "t_ack": INF,
        "t_deliver": INF, "t_e0": -INF, "dt_min": spec.min_event_spacing_s,
        "t_e1": -INF,
        "dt_replan": max(2 * spec.network.tau_max_s, spec.planner.min_replan_interval_s),
        # liveness (protocol._relax_edges): fresh data every dt_check while a detour is flown;
        # a replanning without a conflict only for an arrival at least dt_gain earlier
        "t_check": INF, "dt_check": RELAX_CHECK_PERIOD_S, "dt_gain": RELAX_MIN_GAIN_S,
        # relax attempts at most every dt_relax (one at each receipt cost a planner call at every
        # event of a long chain near a crawling leader: 176 calls in one 12-s run)
        "t_relax": 0.0, "dt_relax": RELAX_RETRY_S,
        # a time-triggered return while escaping (armed by every e2, re-armed by every try)
        "t_resume": INF, "t_resume_end": -INF, "dt_resume": RESUME_RETRY_S,
        "dt_resume_window": RESUME_WINDOW_S,
        # the deadline the planner's on-time tier uses (the relax guard's on-time alternative)
        "t_due": on_time_deadline_s(nominal, limits),
        "s_bar": spec.s_bar_m, "e_bar": spec.e_bar_m,
        "tau_max": spec.network.tau_max_s, "delta_max": float(spec.network.delta_max),
    }
    if network is None:
        from .protocol import build_network

        network = build_network(spec, params)
    world = World(spec, limits, fs, LeaderState(motion), channel, variables, params=dict(params or {}),
                  factors=timing_factors(network), relax_guards=relax_guards(network))
    holder.append(world)
    net = spec.network
    if net.estimator is not None:
        from .estimator import NetworkEstimator

        world.estimator = NetworkEstimator(net.radio, net.tau_c_s, max(net.bits.values()),
                                           spec.leader_v_max_mps + spec.follower_v_max_mps,
                                           net.estimator, bits_request=net.bits["request"])
        d0 = float(np.linalg.norm(np.subtract(spec.follower_start_m, spec.leader_start_m)))
        world.estimator.distance_m = max(d0, 1.0)
        refresh_bounds(world, 0.0)
    return world


def refresh_bounds(w: World, t: float) -> None:
    """Put the estimator's tau_max(t), delta_max(t) in force (they drive (4), (5), timeouts)."""
    est = w.estimator
    if est is None:
        return
    b = est.bounds()
    tau = b.tau_max_s
    if not math.isfinite(tau):
        # No finite bound: the estimator expects no message to be decoded (an outage at the
        # look-ahead distance). Data cannot be relied upon: none is expected, so the missing
        # data at t_k start the e2 escape (section 4). Any message that is still decoded is
        # no slower than the radio's slowest decodable packet, which keeps timers finite.
        tau = w.spec.network.worst_delay_s()
    w.vars["tau_max"] = tau
    w.vars["delta_max"] = float(b.delta_max)
    w.vars["dt_replan"] = max(2 * tau, w.spec.planner.min_replan_interval_s)
    # an outage predicted at the look-ahead distance (estimator.Bounds.undecodable): no check
    # request is spent and no detour is relaxed on data that are not expected to keep coming
    w.vars["undecodable"] = 1.0 if getattr(b, "undecodable", False) else 0.0
    w.log(t, "estimate", tau_max_s=tau, delta_max=b.delta_max, snr_low_db=b.snr_low_db,
          tau_max_estimated_s=b.tau_max_s, reason=b.reason, undecodable=bool(w.vars["undecodable"]),
          **est.state())


# --------------------------------------------------------------------------- messages

def send(w: World, t: float, kind: str, *, retransmission: bool = False,
         estimate: bool = True, **payload: Any) -> Message:
    direction = "LF" if kind == "data" else "FL"
    w.seq += 1
    msg = Message(kind, direction, t, w.seq, estimate, retransmission, payload)
    msg.distance_m = float(np.linalg.norm(w.follower_position(t) - w.leader.motion.position(t)))
    if kind in ("request", "nack"):
        w.asked_s[msg.seq] = t
    w.outbox.append(msg)
    return msg


def draw_fate(w: World, t: float) -> None:
    """Channel 'accept': give each queued message its delay and fate."""
    import heapq

    while w.outbox:
        msg = w.outbox.pop(0)
        fate = w.channel.fate(msg)
        w.fates.append((fate.delivered, fate.delay_s))
        w.messages_sent[msg.kind] = w.messages_sent.get(msg.kind, 0) + 1
        w.log(t, "send", message=msg.kind, seq=msg.seq, direction=msg.direction,
              retransmission=msg.retransmission, delay_s=fate.delay_s,
              **({"purpose": "check"} if msg.payload.get("check") else {}))
        if msg.retransmission:
            w.log(t, "retransmit", message=msg.kind, seq=msg.seq)
        if fate.delivered:
            if fate.delay_s > w.tau_max_s() + 1e-12:
                w.late_deliveries += 1
            w.loss_runs[msg.direction] = 0
            heapq.heappush(w.in_flight, (t + fate.delay_s, msg.seq, msg))
        else:
            w.loss_runs[msg.direction] += 1
            w.max_loss_run = max(w.max_loss_run, w.loss_runs[msg.direction])
            w.log(t, "loss", message=msg.kind, seq=msg.seq, direction=msg.direction)
    w.vars["t_deliver"] = w.in_flight[0][0] if w.in_flight else INF


def pop_delivery(w: World, t: float) -> Message:
    import heapq

    _, _, msg = heapq.heappop(w.in_flight)
    w.vars["t_deliver"] = w.in_flight[0][0] if w.in_flight else INF
    w.log(t, "receive", message=msg.kind, seq=msg.seq, direction=msg.direction,
          sent_s=msg.sent_s, reply_to=msg.payload.get("reply_to"))
    return msg


# --------------------------------------------------------------------------- follower

def _install(w: World, t: float, plan: Plan) -> None:
    if w.plan_contract is not None:
        w.plan_contract(w, t, plan)
    f = w.follower
    # an escape keeps the plan it interrupted (a re-aimed escape keeps the first one's): a return
    # may hand back onto it (planner_moves.resume_from_escape); any other plan ends the escape
    f.interrupted = (f.interrupted if f.plan.kind == "emergency" else f.plan) if plan.kind == "emergency" \
        else None
    if w.quadrotor is not None:
        from .vehicle import log_plan_feasibility

        log_plan_feasibility(w, t, plan)
    f.plan = plan
    f.executed.append(t, plan.trajectory)
    f.version += 1
    w.vars["t_rejoin"] = plan.rejoin_time_s if plan.kind != "emergency" else INF


def _current_schedule_payload(w: World) -> list[float]:
    s = w.follower.schedule
    if s is None or not w.proposed:
        return []
    return list(s.send_times_s[w.follower.schedule_index + 1:])


def a_send_request(w: World, t: float) -> None:
    w.last_request_seq = send(w, t, "request", schedule=_current_schedule_payload(w)).seq
    w.vars["awaiting"] = 1.0
    w.vars["t_req"] = INF  # (t_retry: the edge's reset)


def _note_unanswered(w: World, t: float) -> None:
    """A request unanswered by its retry time: a loss (of it or its reply) for the estimator,
    at the follower's own estimate of the distance (to the leader's plan, else the set's
    centre), so outages the distance trend predicts show in tau_max(t), delta_max(t)."""
    est, f = w.estimator, w.follower
    if est is None or w.vars.get("awaiting", 0.0) <= 0:
        return
    leader = f.leader_plan.position(t) if f.leader_plan is not None else f.pset.centre_m
    est.lost(t, float(np.linalg.norm(w.follower_position(t) - np.asarray(leader, dtype=float))))
    refresh_bounds(w, t)


def a_send_check(w: World, t: float) -> None:
    """A request for fresh data between events (protocol._relax_edges, edge "check").

    It carries every leader send time still due (the next event's too: the leader's stored
    schedule is replaced by a request's), leaves the request state (awaiting, t_req, the
    latest request's number) alone and is not retried: the next check follows dt_check later.
    Sent only while the plan flown arrives RELAX_MIN_GAIN_S or more after the nominal: a plan on
    time has nothing to gain from fresh data, so no message is spent on it."""
    f = w.follower
    if f.plan is None or _late_by_s(f, t) < RELAX_MIN_GAIN_S:
        return  # nothing a relax could gain: no message (the paper's economy of messages)
    if w.vars.get("undecodable", 0.0) > 0:
        return  # the estimator expects no message to be decoded: none is spent
    s = f.schedule
    due = [] if s is None else [x for x in s.send_times_s[max(f.schedule_index, 1):] if x > t]
    send(w, t, "request", schedule=due, check=True)


def a_resend_request(w: World, t: float) -> None:
    _note_unanswered(w, t)
    w.last_request_seq = send(w, t, "request", retransmission=True,
                              schedule=_current_schedule_payload(w)).seq


def a_poll(w: World, t: float) -> None:
    _note_unanswered(w, t)
    w.last_request_seq = send(w, t, "request", schedule=[]).seq
    w.vars["awaiting"] = 1.0
    w.vars["t_poll"] = t + max(w.spec.planner.emergency_poll_s, w.retry_period_s())


def data_time_s(w: World, msg: Message, t: float, at_receipt: bool = False) -> float:
    """The earliest time the data can describe: the set is grown from here.

    Proposed, synchronised clocks: the leader's send stamp (exact). Unsynchronised: a
    reply was sent after its request left, so the request's send time bounds its age
    for sure; data the leader sent on its own can only be dated by t - tau_max(t),
    which is sound only while tau_max(t) really bounds the delay. Earlier method: the
    time of receipt (the data are taken to be current, which is not sound): the edge's
    action `take_data_at_receipt` says so.
    """
    if at_receipt:
        return t
    if w.spec.network.clock == "synchronised":
        return msg.sent_s
    asked = w.asked_s.get(msg.payload.get("reply_to"))
    return asked if asked is not None else t - w.tau_max_s()


def on_track(deviation_m: float, tolerance_m: float) -> bool:
    """A sample |p_s - w_L(t_s)| = deviation_m off the communicated plan counts as on track
    (the schedule is kept) iff it is within the tolerance the schedule's sets are inflated
    by (events.schedule_set). _take_data and the prover (proofs/induction.set_nesting,
    which evaluates it on symbols) both call this."""
    return deviation_m <= tolerance_m


def a_take_data(w: World, t: float) -> None:
    """Apply received leader data (runs before the guards are evaluated)."""
    _take_data(w, t, at_receipt=False)


def a_take_data_at_receipt(w: World, t: float) -> None:
    """Apply received leader data dated at their receipt (earlier method)."""
    _take_data(w, t, at_receipt=True)


def _take_data(w: World, t: float, at_receipt: bool) -> None:
    f, msg, spec = w.follower, w.current_msg, w.spec
    assert msg is not None
    p = msg.payload
    stamp = data_time_s(w, msg, t, at_receipt)
    changed = False
    if stamp >= w.vars["t_sample"] or f.leader_plan is None:
        expected = f.leader_plan.position(stamp) if f.leader_plan is not None else None
        changed = (
            f.leader_plan is None
            or p["plan_id"] != f.leader_plan_id
            or not on_track(float(np.linalg.norm(p["position"] - expected)), spec.deviation_tolerance_m)
        )
        f.set_pset(t, _new_set(spec, p["position"], stamp, p["velocity"]))
        f.leader_plan, f.leader_plan_id = p["plan"], p["plan_id"]
        w.vars["t_sample"] = stamp
    f.last_changed = changed
    if w.estimator is not None:
        # the delay is measured where the clocks allow it: one way with a shared clock, the
        # round trip of the request a reply answers otherwise
        one_way = t - msg.sent_s if w.spec.network.clock == "synchronised" else None
        asked = w.asked_s.get(p.get("reply_to"))
        w.estimator.delivered(t, msg.distance_m, p.get("snr_db"), delay_s=one_way,
                              rtt_s=None if asked is None else t - asked)
        refresh_bounds(w, t)
    w.vars["has_plan"] = 1.0
    if p.get("reply_to") == w.last_request_seq:
        # the reply to the latest request (which carries the newest schedule): done. A
        # reply to an older one brings fresh data but not the leader's copy of the
        # schedule, so the latest request keeps being retried until it is answered.
        w.vars["awaiting"] = 0.0
        w.vars["t_retry"] = INF


def receipt_signals(w: World, t: float, location: str) -> dict[str, float]:
    """d_now (7), d_plan (6), changed, and the candidate plan's d_best and t_free.

    The candidate evasive plan is computed only where a guard needs it (a conflict
    after a change, or any data while escaping) and kept for the edge that installs it.
    """
    f, spec = w.follower, w.spec
    _, d_now = imminent_e2(w.follower_position(t), f.pset, t, spec.s_bar_m, spec.e_bar_m)
    # the look-ahead, not the horizon, bounds the conflict test (horizon independence)
    ahead = lookahead_end_s(t, f.nominal, w.limits)
    known = f.leader_plan is not None
    d_plan = conflict_e1(f.plan.trajectory, f.leader_plan, spec.s_bar_m, spec.e_bar_m, t, ahead)[1] \
        if known else -INF
    sig = {"d_now": d_now, "d_plan": d_plan, "changed": 1.0 if known and f.last_changed else 0.0,
           "t_free": -INF, "d_best": -INF, "gain": -INF, "tried": 0.0, "a_best": INF, "a_plan": -INF}
    f.candidate = None
    if not known:
        # a timed try (protocol._resume_edges) before any data came: no plan to test or plan
        # against, so every guard that needs one reads "not clear" (the group's wait fires)
        return sig
    conflict = f.last_changed and d_plan <= spec.s_bar_m + 2 * spec.e_bar_m
    may_replan = t >= w.vars["t_e1"] + w.vars["dt_replan"]
    relax = _relax_may_hold(w, t, location, sig)
    if location == "emergency" or (conflict and may_replan) or relax:
        cand = plan_evasive(t, f.plan.trajectory, f.nominal, f.leader_plan, w.limits,
                            interrupted=f.interrupted if location == "emergency" else None)
        if relax:
            sig["a_plan"] = arrival_s(f.plan.trajectory, t)
            sig["a_best"] = arrival_s(cand.trajectory, t)
            sig["gain"] = sig["a_plan"] - sig["a_best"]
            sig["tried"] = 1.0
        f.candidate = cand
        sig["d_best"] = cand.min_clearance_m if cand.feasible else -INF
        tc = next_event_time(cand.trajectory, f.pset, w.threshold_m(), t, ahead,
                             spec.follower_v_max_mps)
        sig["t_free"] = (tc - t) if tc is not None else INF
    return sig


# A relax candidate's own signals at their most permissive (the relax guard is monotone in each:
# more clearance, a later first event, an earlier arrival never falsify it); the gain is bounded
# by how late the plan flown is (short of a speed-up past the nominal: a plan on time is never
# relaxed, the paper's economy of planner calls and messages).
_PERMISSIVE_CANDIDATE = {"d_best": INF, "t_free": INF, "a_best": -INF}


def _relax_may_hold(w: World, t: float, location: str, sig: dict[str, float]) -> bool:
    """Whether a relax candidate is worth planning at this receipt: the location's relax guard
    (the automaton's, compiled in w.relax_guards) evaluated on the receipt's signals with the
    candidate's at their most permissive, first with any gain (cheap), then with the gain bounded
    by how late the plan flown is. None where the location has no relax edge, or where the
    estimator expects no message to be decoded (no detour is relaxed on data not expected to
    keep coming)."""
    guard = w.relax_guards.get(location)
    if guard is None or w.vars.get("undecodable", 0.0) > 0:
        return False
    fn, names = guard
    vals = {**w.vars, "t": t, **sig, **_PERMISSIVE_CANDIDATE, "gain": INF, "a_plan": INF}
    if not fn(*(vals[n] for n in names)):
        return False
    f = w.follower
    vals["a_plan"] = arrival_s(f.plan.trajectory, t)
    vals["gain"] = _late_by_s(f, t)
    return bool(fn(*(vals[n] for n in names)))


def _late_by_s(f: FollowerState, t: float) -> float:
    """How much later than the nominal the plan flown reaches the destination (the most a
    relax can gain, short of a speed-up; a plan on time is never relaxed)."""
    return arrival_s(f.plan.trajectory, t) - arrival_s(f.nominal, t)


def a_plan_relax(w: World, t: float) -> None:
    """Install the candidate of a receipt without conflict (protocol._relax_edges)."""
    f = w.follower
    assert f.candidate is not None
    plan = f.candidate
    f.candidate = None
    _install(w, t, plan)
    w.log(t, "plan", plan=plan.kind, offset_m=list(plan.offset_m), blend_s=plan.blend_s,
          min_clearance_m=plan.min_clearance_m, feasible=plan.feasible,
          rejoin_s=plan.rejoin_time_s, relax=True)


def a_plan_evasive(w: World, t: float) -> None:
    f = w.follower
    plan = f.candidate or plan_evasive(t, f.plan.trajectory, f.nominal, f.leader_plan, w.limits)
    f.candidate = None
    _install(w, t, plan)
    w.log(t, "plan", plan=plan.kind, offset_m=list(plan.offset_m), blend_s=plan.blend_s,
          min_clearance_m=plan.min_clearance_m, feasible=plan.feasible,
          rejoin_s=plan.rejoin_time_s)


def a_plan_return(w: World, t: float) -> None:
    f = w.follower
    assert f.candidate is not None
    _install(w, t, f.candidate)
    w.log(t, "plan", plan=f.candidate.kind, offset_m=list(f.candidate.offset_m),
          blend_s=f.candidate.blend_s, min_clearance_m=f.candidate.min_clearance_m,
          feasible=f.candidate.feasible, rejoin_s=f.candidate.rejoin_time_s)
    f.candidate = None


def _emergency_plan(w: World, t: float) -> Plan:
    f, spec = w.follower, w.spec
    measured = w.follower_measured_state(t) if w.follower_measured_state is not None else None
    return plan_emergency(t, f.plan.trajectory, f.pset, w.limits, s_bar_m=spec.s_bar_m,
                          v_leader_max_mps=spec.leader_v_max_mps,
                          tracking_error_m=effective_tracking_error_m(spec),
                          leader_plan=f.leader_plan, nominal=f.nominal,
                          start_state=None if measured is None else measured[:2],
                          tracking_error_at=None if measured is None else
                          (lambda a, j: escape_tracking_error_m(spec, a, j)),
                          start_accel_mps2=None if measured is None else measured[2],
                          **_own_escape_error(w, t))


def _own_escape_error(w: World, t: float) -> dict:
    """plan_emergency's tracking_error_of for a vehicle whose escape flight can be integrated
    (model/vehicle.flown_escape_tracking_error_m; the window is the ramp plus 1.5 s of settling)."""
    if w.follower_escape_error is None:
        return {}
    spec, window = w.spec, flee_ramp_time_s(w.limits.v_max_mps, w.limits.a_max_mps2) + 1.5
    return {"tracking_error_of": lambda esc: flown_escape_tracking_error_m(
                spec, w.follower_escape_error(t, esc, window)),  # type: ignore[misc]
            "tracking_error_floor_m": monitor_tracking_error_m(spec)}


def _install_emergency(w: World, t: float, plan: Plan) -> None:
    f = w.follower
    _install(w, t, plan)
    f.schedule = None
    w.vars.update(t_k=INF, t_ck=-INF, t_req=INF)
    w.vars["t_poll"] = t + max(w.spec.planner.emergency_poll_s, w.retry_period_s())
    d = plan.trajectory.v1_mps / np.linalg.norm(plan.trajectory.v1_mps)  # type: ignore[attr-defined]
    w.log(t, "plan", plan="emergency", direction=[float(x) for x in d], certified=plan.feasible,
          d_L_m=w.spec.leader_v_max_mps * 2 * w.tau_max_s() * max(w.delta_max(), 1))


def a_plan_emergency(w: World, t: float) -> None:
    _install_emergency(w, t, _emergency_plan(w, t))


def a_replan_emergency(w: World, t: float) -> None:
    """Re-aim the escape with fresh data, but only to a direction the new set certifies.

    The running escape stays safe (its certificate used a set that still contains the
    leader); a new one restarts the velocity ramp, so it must earn its own certificate
    from the present velocity, or the chain of restarts can lose more than one closure.
    """
    if not w.follower.last_changed:
        return
    plan = _emergency_plan(w, t)
    if not plan.feasible:
        w.log(t, "plan", plan="emergency", kept=True,
              reason="no direction certified by the new set: the running escape goes on")
        return
    poll = w.vars["t_poll"]
    _install_emergency(w, t, plan)
    w.vars["t_poll"] = poll


def a_nack(w: World, t: float) -> None:
    send(w, t, "nack")


def a_schedule(w: World, t: float) -> None:
    """Predict all future event times (2), (4), (5) and arm the request timer.

    The leads are the automaton's: the resets lead_request, lead_send of the edge that fires
    (w.edge_resets; a call outside an edge, e.g. a test's, reads the first scheduling edge's),
    passed as multiples of tau_max (predict_schedule's form); with tau_max = 0 as seconds over a
    unit tau."""
    f, spec = w.follower, w.spec
    tau = w.tau_max_s()
    own = w.edge_resets
    lead_req = own["lead_request"] if "lead_request" in own else w.factor_s("request_lead")
    lead_send = own["lead_send"] if "lead_send" in own else w.factor_s("send_lead")
    if tau > 0:
        lead_req, lead_send = lead_req / tau, lead_send / tau
    else:
        tau = 1.0
    sched = predict_schedule(
        f.plan.trajectory, f.leader_plan, f.pset, threshold_m=w.threshold_m(), t_now_s=t,
        t_until_s=spec.horizon_s, v_leader_max_mps=spec.leader_v_max_mps,
        v_follower_max_mps=spec.follower_v_max_mps, tau_max_s=tau,
        request_lead_factor=lead_req, send_lead_factor=lead_send,
        deviation_tolerance_m=spec.deviation_tolerance_m, min_spacing_s=spec.min_event_spacing_s,
        max_events=SCHEDULE_MAX_EVENTS,
    )
    f.schedule, f.schedule_index = sched, 0
    w.vars["t_poll"] = INF
    if len(sched):
        w.vars.update(t_k=sched.event_times_s[0], t_ck=sched.send_times_s[0],
                      t_req=max(t, sched.send_times_s[0], _next_request_allowed_s(w)))
    else:
        w.vars.update(t_k=INF, t_ck=-INF, t_req=INF)
    w.log(t, "schedule", event_times_s=list(sched.event_times_s),
          send_times_s=list(sched.send_times_s), infeasible=list(sched.infeasible),
          lead_request_s=lead_req * tau)


def _next_request_allowed_s(w: World) -> float:
    """Requests at least min_event_spacing_s apart: with a zero delay an instant reply to
    a request whose first event is already due would re-trigger it at the same instant
    without end (Zeno; found by the sweep's pursuit from t = 0 on paper-3)."""
    last = w.asked_s.get(w.last_request_seq)
    return -INF if last is None else last + w.spec.min_event_spacing_s


def a_schedule_if_changed(w: World, t: float) -> None:
    if w.follower.last_changed or w.follower.schedule is None:
        a_schedule(w, t)


def a_acknowledge(w: World, t: float) -> None:
    msg = w.current_msg
    if msg is not None and not msg.payload.get("reply", False):
        send(w, t, "ack", estimate=False, ack_seq=msg.seq)


def a_advance_event(w: World, t: float) -> None:
    f = w.follower
    available = w.vars["t_sample"] >= w.vars["t_ck"]
    w.log(t, "e0", t_k=w.vars["t_k"], data_available=available, sample_s=w.vars["t_sample"])
    if not available and w.estimator is not None:
        w.estimator.lost(t)  # the data for t_k did not come: a loss (Assumption 3's sense)
        refresh_bounds(w, t)
    if f.schedule is None:
        w.vars.update(t_k=INF, t_ck=-INF)
        return
    f.schedule_index += 1
    i = f.schedule_index
    if i < len(f.schedule):
        w.vars.update(t_k=f.schedule.event_times_s[i], t_ck=f.schedule.send_times_s[i])
    elif len(f.schedule) >= SCHEDULE_MAX_EVENTS:
        a_schedule(w, t)  # the request ran out of times: predict further and ask again
    else:
        w.vars.update(t_k=INF, t_ck=-INF)


def a_assume_on_track(w: World, t: float) -> None:
    """Earlier method: at an event the data are taken to be there and on the plan."""
    f = w.follower
    if f.leader_plan is not None:
        f.set_pset(t, _new_set(w.spec, f.leader_plan.position(t), t, f.leader_plan.velocity(t)))
    w.log(t, "e0", t_k=t, data_available=False, assumed=True)


# --------------------------------------------------------------------------- leader

def a_store_schedule(w: World, t: float) -> None:
    """A request replaces the leader's stored send times; one without times clears them
    (the follower is escaping and asks on its own until it has a new plan)."""
    msg = w.current_msg
    if msg is None:
        return
    w.leader.send_times = sorted(x for x in msg.payload.get("schedule", []) if x > t)
    w.vars["t_send"] = w.leader.send_times[0] if w.leader.send_times else INF


def _data(w: World, t: float, *, reply: bool, retransmission: bool) -> None:
    m = w.leader.motion
    plan_id, plan = m.communicated(t)
    w.leader.data_seq += 1
    reply_to = w.current_msg.seq if reply and w.current_msg is not None else None
    send(w, t, "data", retransmission=retransmission, position=m.position(t),
         velocity=m.velocity(t), plan=plan, plan_id=plan_id, reply=reply, reply_to=reply_to)


def a_send_data(w: World, t: float) -> None:
    reply = w.current_msg is not None and w.current_msg.kind in ("request", "nack")
    _data(w, t, reply=reply, retransmission=False)


def a_resend_data(w: World, t: float) -> None:
    _data(w, t, reply=False, retransmission=True)


def a_advance_send(w: World, t: float) -> None:
    times = [x for x in w.leader.send_times if x > t + 1e-12]
    w.leader.send_times = times
    w.vars["t_send"] = times[0] if times else INF


def a_take_ack(w: World, t: float) -> None:
    w.vars["t_ack"] = INF


def a_deliver_next(w: World, t: float) -> None:
    """Handled by the simulator (it routes the message to its receiver)."""


ACTIONS: dict[str, Callable[[World, float], None]] = {
    "send_request": a_send_request,
    "resend_request": a_resend_request,
    "send_check": a_send_check,
    "poll": a_poll,
    "take_data": a_take_data,
    "take_data_at_receipt": a_take_data_at_receipt,
    "plan_evasive": a_plan_evasive,
    "plan_return": a_plan_return,
    "plan_relax": a_plan_relax,
    "plan_emergency": a_plan_emergency,
    "nack": a_nack,
    "replan_emergency": a_replan_emergency,
    "schedule": a_schedule,
    "schedule_if_changed": a_schedule_if_changed,
    "acknowledge": a_acknowledge,
    "advance_event": a_advance_event,
    "assume_on_track": a_assume_on_track,
    "store_schedule": a_store_schedule,
    "send_data": a_send_data,
    "resend_data": a_resend_data,
    "advance_send": a_advance_send,
    "take_ack": a_take_ack,
    "draw_fate": draw_fate,
    "deliver_next": a_deliver_next,
}
PRE_GUARD_ACTIONS = frozenset({"take_data", "take_data_at_receipt"})
