"""Execute an automaton network: exact event times, flows in closed form.

Between discrete transitions every flow is a closed-form curve, so the simulator
jumps from one enabling instant to the next. For each time-triggered edge the
guard (a conjunction of atoms) is split once into static atoms (no t), timer atoms
(t >= X or t <= X, solved exactly) and at most one signal atom (f_k <= c, located
by the certified crossing search of model/events.py). Message edges fire on
delivery; among simultaneous edges the lowest priority number wins. Edges are
urgent: an edge fires at the first instant its guard holds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sp

from .automaton import Automaton, Edge, Network, sym
from .channel import Channel, SpecChannel
from .events import event_crossing, event_lipschitz_mps
from .leader import LeaderMotion, leader_from_spec
from .protocol import FOLLOWER, LEADER, build_network
from .rules import (
    ACTIONS,
    PRE_GUARD_ACTIONS,
    World,
    build_world,
    draw_fate,
    pop_delivery,
    receipt_signals,
)
from .spec import Spec
from .vehicle import PointMass

__all__ = ["Simulator", "SimulationRun", "simulate", "SimulationError"]

INF = float("inf")
_T, _F = sym("t"), sym("f_k")
# The signals rules.receipt_signals computes (at a receipt, or when a timed edge that reads them is
# due: protocol._resume_edges); a timed guard's atoms over them are evaluated only then.
RECEIPT_SIGNALS = frozenset({"d_now", "d_plan", "changed", "t_free", "d_best", "gain", "a_best", "a_plan",
                             "tried"})
_MAX_FIRINGS_AT_ONE_INSTANT = 500


class SimulationError(RuntimeError):
    pass


# Compiled once per process and shared by every run (a sweep builds thousands of
# simulators over the same few dozen expressions). Keyed by the sympy expression itself
# (structural equality and hash), so a network built again, or with other parameters
# that change an expression, maps to the right compiled form.
_FN_CACHE: dict[sp.Basic, tuple[Callable[..., Any], tuple[str, ...]]] = {}
_GUARD_CACHE: dict[sp.Basic, _Guard] = {}


def _fn(expr: sp.Basic) -> tuple[Callable[..., Any], tuple[str, ...]]:
    hit = _FN_CACHE.get(expr)
    if hit is not None:
        return hit
    names = tuple(sorted(s.name for s in expr.free_symbols))
    f = sp.lambdify([sym(n) for n in names], expr, modules="math")
    _FN_CACHE[expr] = (f, names)
    return f, names


def _guard(expr: sp.Basic) -> _Guard:
    """The compiled guard (immutable once built, so shared by every run)."""
    g = _GUARD_CACHE.get(expr)
    if g is None:
        g = _GUARD_CACHE[expr] = _Guard(expr)
    return g


def _reset_value(expr: sp.Basic, vals: dict[str, float]) -> float:
    """A reset's value: the compiled expression on the values in force (what `subs` gave)."""
    f, names = _fn(expr)
    return float(f(*(vals[n] for n in names)))


class _Guard:
    """A guard split into static, timer and signal atoms (see module docstring)."""

    def __init__(self, expr: sp.Basic) -> None:
        self.expr = expr
        self.full, self.full_names = _fn(expr)
        self.static: list[tuple[Callable[..., Any], tuple[str, ...]]] = []
        self.lower: list[tuple[Callable[..., Any], tuple[str, ...]]] = []
        self.upper: list[tuple[Callable[..., Any], tuple[str, ...]]] = []
        self.signal: tuple[Callable[..., Any], tuple[str, ...]] | None = None
        self.deferred = False  # atoms over receipt signals: decided when the timers are due
        self.timed_ok = True
        for atom in sp.And.make_args(expr) if expr != sp.true else ():
            free = atom.free_symbols
            if {x.name for x in free} & RECEIPT_SIGNALS and _T not in free and _F not in free:
                self.deferred = True
                continue
            if _F in free:
                if not isinstance(atom, sp.core.relational.LessThan) or (atom.lhs != _F) or \
                        (_T in atom.rhs.free_symbols) or (_F in atom.rhs.free_symbols):
                    self.timed_ok = False
                    continue
                self.signal = _fn(atom.rhs)
            elif _T in free:
                rel = atom
                if not isinstance(rel, sp.core.relational.GreaterThan | sp.core.relational.LessThan):
                    self.timed_ok = False
                    continue
                diff = sp.expand(rel.lhs - rel.rhs)  # atom is diff >= 0 or diff <= 0
                a = diff.coeff(_T)
                rest = sp.simplify(diff - a * _T)
                if a not in (1, -1) or _T in rest.free_symbols:
                    self.timed_ok = False
                    continue
                bound = _fn(-rest / a)
                ge = isinstance(rel, sp.core.relational.GreaterThan)
                (self.lower if (ge == (a > 0)) else self.upper).append(bound)
            else:
                self.static.append(_fn(atom))

    @staticmethod
    def _call(fn: tuple[Callable[..., Any], tuple[str, ...]], values: dict[str, float]) -> Any:
        f, names = fn
        return f(*(values[n] for n in names))

    def holds(self, values: dict[str, float]) -> bool:
        return bool(self._call((self.full, self.full_names), values))


@dataclass
class SimulationRun:
    spec: Spec
    network: Network
    world: World
    locations: dict[str, str]
    vehicle: PointMass
    quadrotor: Any = None  # model.vehicle.QuadrotorVehicle when the follower is a quadrotor
    leader_flown: Any = None  # model.vehicle.SampledMotion when the leader is a quadrotor

    @property
    def events(self) -> list[dict[str, Any]]:
        return self.world.events

    @property
    def follower_actual(self):
        """What the vehicle really flies (the point mass tracks its reference exactly; a
        quadrotor's motion is its integrated closed loop, sampled at the controller rate)."""
        if self.quadrotor is not None:
            return self.quadrotor.motion(self.spec.horizon_s)
        return self.vehicle.track(self.world.follower.executed)

    @property
    def leader(self) -> LeaderMotion:
        if self.leader_flown is not None:  # true positions flown; what it sends stays the motion
            from .vehicle import FlownLeader

            return FlownLeader(self.world.leader.motion, self.leader_flown)  # type: ignore[return-value]
        return self.world.leader.motion

    @property
    def mode_history(self) -> list[tuple[float, str]]:
        return self.world.follower.mode_history


def default_channel(spec: Spec) -> Channel:
    """The spec's channel: the radio model where given, else fixed delays and loss rules."""
    net = spec.network
    if net.radio is not None:
        from .radio import RadioChannel

        return RadioChannel(net.radio, net.tau_c_s, net.bits)
    return SpecChannel(net)


def _own_escape_error(world: World, quad: Any) -> Callable[[float, Any, float], float]:
    """The e2 certificate's own-flight check (QuadrotorVehicle.escape_error_m) while this model is
    the vehicle that flies; inf (no certificate from it: the table's figure decides) once a caller
    has put another source of the true position in its place (mavlink_bridge: a real vehicle)."""
    def own(t_s: float, escape: Any, window_s: float) -> float:
        if world.follower_measured != quad.position:
            return math.inf
        return quad.escape_error_m(t_s, escape, window_s)

    return own


class Simulator:
    """Runs one spec's automaton network with a channel (the spec's, unless given)."""

    def __init__(self, spec: Spec, channel: Channel | None = None,
                 leader_factory: Callable[[Callable[[float], np.ndarray]], LeaderMotion] | None = None,
                 network: Network | None = None) -> None:
        self.spec = spec
        self.network = network or build_network(spec)
        factory = leader_factory or (lambda fpos: leader_from_spec(spec, fpos))
        self.world = build_world(spec, channel or default_channel(spec), factory,
                                 self.network.parameters, network=self.network)
        self.loc = {a.name: a.initial for a in self.network.automata}
        self.quadrotor = None
        if spec.follower_quadrotor is not None:
            from .vehicle import QuadrotorVehicle

            # the follower's true position: its closed loop integrated causally along the
            # executed reference (eqn 7, the e2 rule, the pursuit leader and the channel use it)
            self.quadrotor = QuadrotorVehicle(spec.follower_quadrotor, self.world.follower.executed)
            self.world.follower_measured = self.quadrotor.position
            self.world.follower_measured_state = self.quadrotor.measured_state
            self.world.follower_escape_error = _own_escape_error(self.world, self.quadrotor)
            self.world.quadrotor = spec.follower_quadrotor
            from dataclasses import replace

            from .vehicle import flyable_check

            self.world.limits = replace(self.world.limits,
                                        flyable=flyable_check(spec.follower_quadrotor, spec.horizon_s),
                                        smooth_handovers=True)
        self._guards: dict[int, _Guard] = {}
        self._crossing_cache: dict[tuple[int, int], tuple[float, float]] = {}
        self._t, self._last_t, self._same_instant = 0.0, -1.0, 0  # advance_to's clock
        for a in self.network.automata:
            for e in a.edges:
                g = _guard(e.guard)
                if e.trigger is None and not g.timed_ok:
                    raise SimulationError(f"{a.name}: edge {e.label!r} has a guard the simulator "
                                          f"cannot time: {e.guard}")
                self._guards[id(e)] = g

    # ---------------------------------------------------------------- guards
    def _values(self, t: float, extra: dict[str, float] | None = None) -> dict[str, float]:
        v = dict(self.world.vars)
        v["t"] = t
        if extra:
            v.update(extra)
        return v

    def _earliest(self, e: Edge, t: float) -> float:
        g = self._guards[id(e)]
        vals = self._values(t)
        for atom in g.static:
            if not g._call(atom, vals):
                return INF
        lo = t
        for b in g.lower:
            lo = max(lo, float(g._call(b, vals)))
        if lo == INF:
            return INF
        for b in g.upper:
            if lo > float(g._call(b, vals)):
                return INF
        if g.signal is not None:
            c = float(g._call(g.signal, vals))
            lo = self._crossing(e, lo, c)
            for b in g.upper:
                if lo > float(g._call(b, vals)):
                    return INF
        return lo

    def _crossing(self, e: Edge, lo: float, c: float) -> float:
        f = self.world.follower
        key = (id(e), f.version)
        hit = self._crossing_cache.get(key)
        if hit is not None and hit[0] <= lo <= hit[1]:
            return hit[1]
        spec = self.spec
        lip = event_lipschitz_mps(spec.follower_v_max_mps, f.pset, spec.horizon_s)
        tc = event_crossing(f.plan.trajectory, f.pset, self.world.threshold_m(), c, lip, lo, spec.horizon_s)
        res = INF if tc is None else tc
        self._crossing_cache[key] = (lo, res)
        return res

    # ---------------------------------------------------------------- firing
    def _set_location(self, a: Automaton, target: str, t: float) -> None:
        if self.loc[a.name] != target:
            self.loc[a.name] = target
            if a.name == FOLLOWER:
                self.world.follower.mode_history.append((t, target))

    def _fire(self, a: Automaton, e: Edge, t: float, pre_done: bool = False,
              vals: dict[str, float] | None = None) -> None:
        w = self.world
        src = self.loc[a.name]
        # a receipt's resets read its signals too (the relax back-off reads `tried`)
        vals = self._values(t) if vals is None else vals
        new_vals = {var: _reset_value(expr, vals) for var, expr in e.resets}
        w.edge_resets = new_vals  # the firing edge's own values (a_schedule reads its leads)
        for name in e.actions:
            if pre_done and name in PRE_GUARD_ACTIONS:
                continue
            ACTIONS[name](w, t)
        w.edge_resets = {}
        w.vars.update(new_vals)
        if e.label in ("e1", "e2", "rejoin"):
            w.log(t, e.label, automaton=a.name, source=src, target=e.target, rule=e.paper)
        self._set_location(a, e.target, t)
        if w.outbox:
            draw_fate(w, t)

    def _deliver(self, t: float) -> None:
        w = self.world
        msg = pop_delivery(w, t)
        receiver = self.network.automaton(FOLLOWER if msg.direction == "LF" else LEADER)
        loc = self.loc[receiver.name]
        edges = sorted((e for e in receiver.edges_from(loc) if e.trigger == "?" + msg.kind),
                       key=lambda e: e.priority)
        if not edges:
            w.log(t, "ignored", message=msg.kind, seq=msg.seq, location=loc)
            return
        w.current_msg = msg
        pre = [n for n in edges[0].actions if n in PRE_GUARD_ACTIONS]
        for name in pre:
            ACTIONS[name](w, t)
        extra: dict[str, float] = {}
        if any(self._guards[id(e)].full_names and set(self._guards[id(e)].full_names)
               & RECEIPT_SIGNALS for e in edges):
            extra = receipt_signals(w, t, loc)
        vals = self._values(t, extra)
        if extra:
            w.log(t, "check", location=loc, **{k: (None if abs(v) == INF else v)
                                                for k, v in extra.items()})
        for e in edges:
            if self._guards[id(e)].holds(vals):
                self._fire(receiver, e, t, pre_done=bool(pre), vals=vals)
                break
        else:
            w.log(t, "ignored", message=msg.kind, seq=msg.seq, location=loc)
        w.current_msg = None

    def advance_to(self, t_until_s: float) -> float:
        """Fire every transition due at or before t_until_s (urgent semantics, in order).

        The batch run is advance_to(horizon); a real-time driver (the MAVLink bridge) calls
        it with the wall clock, after updating the follower's measured position. Returns
        the time of the next transition due (inf if none)."""
        channel_name = self.network.automata[-1].name
        while True:
            best: tuple[float, int, int, Edge, Automaton] | None = None
            for order, a in enumerate(self.network.automata):
                for e in a.edges_from(self.loc[a.name]):
                    if e.trigger is not None:
                        continue
                    te = self._earliest(e, self._t)
                    if te == INF:
                        continue
                    key = (te, e.priority, order)
                    if best is None or key < best[:3]:
                        best = (te, e.priority, order, e, a)
            if best is None or best[0] > t_until_s:
                self._t = max(self._t, t_until_s)
                return INF if best is None else best[0]
            t = best[0]
            self._same_instant = self._same_instant + 1 if t == self._last_t else 0
            self._last_t = t
            if self._same_instant > _MAX_FIRINGS_AT_ONE_INSTANT:
                raise SimulationError(f"more than {_MAX_FIRINGS_AT_ONE_INSTANT} transitions at "
                                      f"t = {t:.9f} s (Zeno behaviour); last edge {best[3].label}")
            self._t = t
            e, a = best[3], best[4]
            if a.name == channel_name and e.label == "deliver":
                self._deliver(t)
            elif self._guards[id(e)].deferred:
                self._timed_receipt(a, t)
            else:
                self._fire(a, e, t)

    def _timed_receipt(self, a: Automaton, t: float) -> None:
        """Timed edges whose guards read receipt signals (protocol._resume_edges) are due: the
        signals are computed on the data at hand, as at a receipt, and the first of the due edges
        (by priority) whose whole guard holds fires. The automaton's guards of such a group cover
        their timer window; if none holds, that is a modelling error, never a silent skip."""
        w = self.world
        loc = self.loc[a.name]
        due = sorted((x for x in a.edges_from(loc) if x.trigger is None and self._guards[id(x)].deferred
                      and self._earliest(x, t) <= t), key=lambda x: x.priority)
        extra = receipt_signals(w, t, loc)
        vals = self._values(t, extra)
        w.log(t, "check", location=loc, timed=True, **{k: (None if abs(v) == INF else v)
                                                       for k, v in extra.items()})
        for x in due:
            if self._guards[id(x)].holds(vals):
                self._fire(a, x, t, vals=vals)
                return
        raise SimulationError(f"{a.name}.{loc}: timed edges {[x.label for x in due]} are due at "
                              f"t = {t:.9f} s but none of their guards holds on the signals")

    def fork(self, memo: dict[int, Any] | None = None) -> Simulator:
        """An independent copy of this run's state (proofs/tree.py explores the adversary's
        choices from it). The immutable parts are shared, not copied: the spec, the network
        and the compiled guards (keyed by the shared edges). `memo` may map more objects
        (by id) to what the copy should hold instead, e.g. another channel."""
        import copy

        memo = {} if memo is None else memo
        for shared in (self.spec, self.network, self._guards, self.world.factors, self.world.limits):
            memo.setdefault(id(shared), shared)
        return copy.deepcopy(self, memo)

    def run(self) -> SimulationRun:
        spec = self.spec
        self.advance_to(spec.horizon_s)
        return self.finish()

    def finish(self) -> SimulationRun:
        """Close the run at the horizon and hand over the results."""
        spec, w = self.spec, self.world
        w.log(spec.horizon_s, "end")
        vehicle = PointMass(spec.follower_v_max_mps, spec.follower_a_max_mps2,
                            spec.tracking_error_bound_m)
        if self.quadrotor is not None:
            self.quadrotor.advance(spec.horizon_s)
        flown = None
        if spec.leader_quadrotor is not None:
            from .vehicle import fly_leader

            flown = fly_leader(spec, w.leader.motion)
        return SimulationRun(spec, self.network, w, dict(self.loc), vehicle, self.quadrotor, flown)


_NETWORK_CACHE: dict[str, Network] = {}


def network_for(spec: Spec, overrides: dict[str, float] | None = None) -> Network:
    """build_network(spec, overrides), built once per process for every spec that differs only
    in the leader's actual motion (the adversary's choice, which no guard reads): a sweep's
    runs share one immutable network instead of rebuilding its sympy expressions per run.
    Keyed by the spec's full text form without that motion, so any other change rebuilds."""
    from dataclasses import replace

    from .spec import LeaderMotionSpec

    key = repr((replace(spec, leader_motion=LeaderMotionSpec()), sorted((overrides or {}).items())))
    net = _NETWORK_CACHE.get(key)
    if net is None:
        net = _NETWORK_CACHE[key] = build_network(spec, overrides)
    return net


def simulate(spec: Spec, channel: Channel | None = None) -> SimulationRun:
    # the network from network_for (immutable, shared like a sweep's runs share it): building its
    # sympy expressions again was about 12 ms of a 0.2 s warm paper-3-quad run
    return Simulator(spec, channel, network=network_for(spec)).run()
