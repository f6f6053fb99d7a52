"""Mutation power on the model's own code: plant one declared bug, see what notices.

Each `Mutant` names a file of the sources (as laid out in the repository: model/...,
proofs/...), an exact snippet that must occur there exactly once, its replacement, the
rule it breaks and the rule's kind. A mutant is applied in a temporary copy of the
sources (never the checkout in place), imported from there in fresh subprocesses, and
judged by three detectors:

(a) the obligations: `discharge_all` on the shipped point-mass specs; killed when any
    certificate's verdict differs from the unmutated sources' (or the prover crashes);
(b) the sweep: paper-3's quick adversary grid (run by `exhaustive.run_one`, stopped at
    the first violating or crashing run), then, if that finds nothing, the falsifier;
(c) a fast test subset chosen per mutant (pytest -x in the copy).
With `Settings.first_kill` (the quick settings) the detectors run in that order and stop
at the first that kills (the obligations take seconds, the sweep and tests minutes).

Kinds: "safety" (a rule the separation argument rests on), "timing" (late data are
covered by the e2 escape: more escapes, no loss of separation), "liveness", "assumption"
(the environment model leaves an assumption the proof takes), "statistical" (the
estimator's confidence premise), "prover" (the prover's own reading of the rules; the
sweep cannot see those). `equivalent` states why a mutant cannot change any behaviour.
proofs/README.md section 15 states the method and what a survivor means.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

__all__ = ["Mutant", "MUTANTS", "Settings", "MutantResult", "source_file", "snippet_problems",
           "source_copy", "applied", "run_mutants", "format_table", "score"]

KINDS = ("safety", "timing", "liveness", "assumption", "statistical", "prover")
# The sub-packages of `ebca` and the repository folders they are installed from (pyproject).
PACKAGES = {"model": "ebca.model", "proofs": "ebca.proofs", "mavlink_bridge": "ebca.mavlink_bridge",
            "spec": "ebca.spec", "ebca": "ebca"}
POINT_MASS_SPECS = ("paper-1", "paper-2", "paper-3", "channel-degrading", "channel-degrading-fixed")
QUICK_SPECS = ("paper-2", "paper-3")
FAST_TESTS = ("tests/test_events.py", "tests/test_prediction.py")
# Detector specs beyond the shipped ones (built from paper-3 in `detector_spec`):
#   paper-3-tight: e_bar 1 mm below C + eps with a typed tracking error of 5 cm (the threshold is
#     refuted by 1 mm: a mutant that shrinks C or eps flips it; the monitor's margin shows eps);
#   accel-ball: paper-3 with the accel_ball set, a straight leader within a_L (synchronised).
# Specs the loader must refuse (a mutant of its checks lets one load: a detection):
#   quad-over-limit: paper-3-quad with a_F,max 1.5 x the derived flyable limit;
#   accel-ball-unsync: accel-ball with unsynchronised clocks.
#   paper-3-lossy: paper-3 with 10 % random losses beside its loss rule (the channel's run bound is
#     1 + delta_max = 2 > delta_max: the assumption certificate refutes it; only those are decided).
EXTRA_SPECS = ("paper-3-tight", "accel-ball", "paper-3-lossy")
ASSUMPTION_ONLY_SPECS = ("paper-3-lossy",)
REFUSED_SPECS = ("quad-over-limit", "accel-ball-unsync")
BOX_SPECS = ("paper-3", "paper-3-tight")  # the box formulas at the spec's point (`_box_at_point`)


@dataclass(frozen=True)
class Mutant:
    name: str
    file: str  # repository path, e.g. "model/events.py"
    snippet: str  # must occur exactly once in the file
    replacement: str
    rule: str  # what the mutant breaks
    kind: str  # one of KINDS
    tests: tuple[str, ...] = FAST_TESTS  # pytest node ids run for (c)
    sweep_spec: str = "paper-3"
    equivalent: str | None = None  # the reason no behaviour can change, if none can
    # at least this many quick-grid runs for (b) (the case that shows the mutant comes later in
    # _sweep_order than a budgeted sweep's first runs); None: the settings' number
    sweep_runs: int | None = None

    @property
    def safety(self) -> bool:
        return self.kind == "safety"


_SOUND = ("tests/test_check_soundness.py::test_mutating_the_automaton_flips_a_verdict",
          "tests/test_check_soundness.py::test_refutations_name_the_edge_and_give_numbers",
          "tests/test_check_soundness.py::test_the_simulator_reads_the_factors_from_the_automaton",
          "tests/test_check_soundness.py::test_channels_that_lose_more_in_a_row_than_delta_max_are_refuted")
_INV = ("tests/test_invariants.py::test_escape_keeps_s_bar_with_a_tight_threshold_and_re_aims",
        "tests/test_invariants.py::test_proposed_method_invariants")
_EST = ("tests/test_estimator.py::test_delay_bound_covers_at_least_the_stated_confidence",
        "tests/test_estimator.py::test_bounds_learned_without_a_spec_cover_generated_channels")
_KILLS = "tests/test_mutant_kills.py::"  # tests written to kill one mutant each
_ISO = ("tests/test_estimator.py::test_isotonic_upper_envelope_is_above_a_monotone_map",
        "tests/test_estimator.py::test_outliers_never_make_the_isotonic_bound_optimistic")
_HURRY = ("tests/test_liveness.py::test_the_chosen_plan_is_never_later_than_a_fully_clear_hurry",
          "tests/test_liveness.py::test_a_leader_onto_the_destination_before_the_arrival_is_beaten_there",
          "tests/test_liveness.py::test_every_offered_hurry_keeps_the_full_clearance_up_to_its_own_arrival")
_ROOM = ("tests/test_liveness.py::test_a_return_requests_with_the_lead_its_edge_states_and_one_loss_is_"
         "retried_in_time")
_ROOM_KILL = "test_the_return_lead_is_read_by_timeliness_and_return_plan"  # (in _KILLS)
_QUAD_EPS = ("tests/test_quadrotor_sim.py::test_e2_certificate_and_monitor_use_the_computed_bound",)
INVARIANT_EXAMPLES = "10"  # generated specs per run of test_proposed_method_invariants (default 30)
_RESUME = ("tests/test_liveness.py::test_a_return_onto_the_interrupted_plan_keeps_the_limits_and_arrives_"
           "when_it_says",)
MUTANTS: tuple[Mutant, ...] = (
    # ---- the eight kinds of issue 14
    Mutant("event_lipschitz", "model/events.py",
           "    return v_follower_max_mps + pset.growth_rate_bound(t_until_s)\n",
           "    return v_follower_max_mps\n",
           "eqn (3) certified search: |f_k'| <= V_F + V_L (README 2); without V_L crossings can be skipped",
           "safety", tests=("tests/test_mutation.py::test_a_brief_dip_below_the_threshold_is_never_skipped",)
           + FAST_TESTS),
    Mutant("request_lead_events", "model/events.py",
           "        lead = (request_lead_factor if k == 0 else send_lead_factor) * tau_max_s\n",
           "        lead = send_lead_factor * tau_max_s\n",
           "eqn (4) in the simulator's schedule: request at t_1 - tau_max instead of t_1 - 2 tau_max",
           "timing", tests=FAST_TESTS + _SOUND),
    Mutant("set_growth_time", "model/events.py",
           "        centre_m=leader_plan.position(t_send_s),\n        sample_time_s=t_send_s,\n",
           "        centre_m=leader_plan.position(t_event_s),\n        sample_time_s=t_event_s,\n",
           "schedule: set for k >= 2 grown from t_k-1 (the paper's text) instead of t_c,k-1 (README 2)",
           "safety"),
    Mutant("set_radius_speed", "model/prediction.py",
           "        return self.radius0_m + self.v_max_mps * np.maximum(",
           "        return self.radius0_m + 0.5 * self.v_max_mps * np.maximum(",
           "P_L radius grows at v_L,max / 2 (Assumption 1 says v_L,max)", "safety"),
    Mutant("retry_period", "model/protocol.py",
           'retry=sp.Max(exact(p["retry_timeout_tau"]) * tau_max, dt_min),',
           'retry=sp.Max(exact(p["retry_timeout_tau"]) * tau_max * 3, dt_min),',
           "5.3: unanswered request resent after 6 tau_max instead of 2 tau_max", "liveness",
           tests=_SOUND),
    Mutant("escape_cert_no_radius", "model/planner.py",
           "    return projection_m >= s_bar_m + radius_m + closure_m\n",
           "    return projection_m >= s_bar_m + closure_m\n",
           "escape certificate (p_F - c).d >= s_bar + r + C(u0) without the set radius r (README 3)",
           "safety", tests=_INV),
    Mutant("closure_ramp_time", "model/planner.py",
           "    T = flee_ramp_time_s(vf, a_follower_max_mps2)\n    k = min(",
           "    T = flee_ramp_time_s(vf, 2 * a_follower_max_mps2)\n    k = min(",
           "escape closure C(u0) computed with half the ramp time (certificate optimistic by C/2)",
           "safety", tests=_INV),
    Mutant("eqn7_guard", "model/protocol.py",
           "                  sp.Or(d_now <= s_bar + e_bar, sp.And(conflict, d_best <= s_bar + e_bar, "
           "may_replan)),\n",
           "                  sp.Or(d_now <= s_bar, sp.And(conflict, d_best <= s_bar + e_bar, "
           "may_replan)),\n",
           "eqn (7) guard on receipt d_now <= s_bar instead of s_bar + e_bar (data in between ignored)",
           "safety", tests=_SOUND),
    # ---- more rules of the automaton and the simulator's actions
    Mutant("ack_timeout", "model/protocol.py",
           'ack_timeout=exact(p["ack_timeout_tau"]) * tau_max)',
           'ack_timeout=exact(p["ack_timeout_tau"]) * tau_max * 2)',
           "5.3: unacknowledged data resent after 4 tau_max instead of 2 tau_max", "liveness",
           tests=_SOUND),
    Mutant("e2_on_loss_late", "model/protocol.py",
           '"e2", sp.And(t >= t_k, t_sample < t_ck), None, fx=fx,\n',
           '"e2", sp.And(t >= t_k + tau_max, t_sample < t_ck), None, fx=fx,\n',
           "5.3: e2 on missing data tau_max after t_k instead of at t_k", "safety",
           tests=_SOUND),
    Mutant("dating_at_receipt", "model/rules.py",
           '    if w.spec.network.clock == "synchronised":\n        return msg.sent_s\n',
           '    if w.spec.network.clock == "synchronised":\n        return t\n',
           "set grown from the time of receipt under the action take_data (which promises the stamp)",
           "safety", tests=_INV),
    Mutant("planner_clearance", "model/rules.py",
           "clearance_required_m=spec.s_bar_m + 2 * spec.e_bar_m, margin_m=",
           "clearance_required_m=spec.s_bar_m + spec.e_bar_m, margin_m=",
           "e1 planner's clearance s_bar + e_bar instead of s_bar + 2 e_bar (eqn 6's criterion)",
           "timing", tests=_INV),
    Mutant("rejoin_t_free_lead", "model/protocol.py",
           "    need = (fx.request_lead if fx is not None and proposed else 0) + dt_min\n",
           "    need = dt_min\n",
           "5.3: return plan accepted with t_free < the request lead of (4)", "timing",
           tests=_SOUND),
    Mutant("delta_max_channel", "model/channel.py",
           "self._run[msg.direction] < net.delta_max):",
           "self._run[msg.direction] <= net.delta_max):",
           "Assumption 3 in the channel: random draws may lose delta_max + 1 messages in a row",
           "assumption", tests=(_KILLS + "test_the_spec_channel_never_loses_more_than_delta_max_in_a_row",)
           + _INV[1:]),
    Mutant("estimator_quantile", "model/estimator.py",
           "        self.alpha = 1.0 - settings.confidence\n",
           "        self.alpha = 10.0 * (1.0 - settings.confidence)\n",
           "estimator bounds at 1 - 10 (1 - confidence): tau_max(t), delta_max(t) too small",
           "statistical", tests=_EST, sweep_spec="channel-degrading"),
    Mutant("on_track_tolerance", "model/rules.py",
           "    return deviation_m <= tolerance_m\n",
           "    return deviation_m <= 10 * tolerance_m\n",
           "a sample 10x the tolerance off the plan counts as on track; the schedule's sets "
           "are inflated by 1x only (README 2)", "safety", tests=_INV),
    Mutant("event_threshold", "model/rules.py",
           "        return self.spec.s_bar_m + self.spec.e_bar_m\n",
           "        return self.spec.s_bar_m + 0.5 * self.spec.e_bar_m\n",
           "eqn (3) event at s_bar + e_bar / 2 in the simulator (the automaton's f_k <= 0 reads it)",
           "safety", tests=_INV + (_KILLS + "test_first_event_is_where_the_plan_reaches_s_bar_plus_e_bar",)),
    Mutant("escape_ramp_time", "model/planner.py",
           "    return 2.0 * v_max_mps * SMOOTHSTEP_MAX_D1 / a_max_mps2\n",
           "    return v_max_mps * SMOOTHSTEP_MAX_D1 / a_max_mps2\n",
           "escape ramp T = V_F S'max / A_F: the escape needs 2 a_F,max (not flyable)", "safety",
           tests=_INV + (_KILLS + "test_every_escape_plan_stays_within_the_follower_limits",)),
    Mutant("replan_emergency_uncertified", "model/rules.py",
           "    if not plan.feasible:\n        w.log(t, \"plan\", plan=\"emergency\", kept=True,",
           "    if False:\n        w.log(t, \"plan\", plan=\"emergency\", kept=True,",
           "re-aim of a running escape to a direction the new set does not certify", "safety",
           tests=_INV),
    # ---- the prover's own reading of the rules
    Mutant("prover_priority_order", "proofs/rules_read.py",
           "and not (trigger is None and _harmless(e, loc))), key=lambda e: e.priority)",
           "and not (trigger is None and _harmless(e, loc))), key=lambda e: -e.priority)",
           "the prover reads the edges in reverse priority (which edge fires first)", "prover",
           tests=_SOUND),
    Mutant("prover_run_bound", "model/spec.py",
           "        best += net.delta_max\n",
           "        best += 0\n",
           "Assumption 3 check: random losses add no run (the prover's assumption certificate)",
           "prover", tests=_SOUND[3:]),
    # ---- session 7: the code added in session 6 (the accel_ball set, the estimator's delay map and
    # run prior, the hurry family, the quadrotor's e2 tracking error and flyable limit, the monitor,
    # the box formulas) and callers that pass the prover's functions other arguments
    Mutant("accel_ball_radius", "model/prediction.py",
           "        return self.radius0_m + 0.5 * self.a_max_mps2 * tau**2\n",
           "        return self.radius0_m + 0.25 * self.a_max_mps2 * tau**2\n",
           "accel_ball: the acceleration ball's radius a_L tau^2 / 4 (a leader within a_L leaves it)",
           "safety", tests=(_KILLS + "test_the_accel_ball_certificate_reads_the_balls_radius_and_growth",),
           sweep_spec="accel-ball"),
    Mutant("accel_certificate_radius", "model/prediction.py",
           "        return _min(r_speed, tau * along + self.acc_radius(tau))\n",
           "        return _min(r_speed, self.acc_radius(tau))\n",
           "accel_ball: the e2 certificate's support without the acceleration ball's shift tau v_s . d "
           "(the set reaches past it along v_s: red team r3-accel-ball-head-on's kind)",
           "safety", tests=("tests/test_accel_certificate.py",), sweep_spec="accel-ball"),
    Mutant("accel_ball_growth", "model/prediction.py",
           "        return _max(self.v_max_mps, _norm(self.velocity_mps) + self.a_max_mps2 * tau)\n",
           "        return _max(self.v_max_mps, _norm(self.velocity_mps))\n",
           "accel_ball: the event search's growth bound without a_L tau (cells certified free wrongly)",
           "safety", tests=(_KILLS + "test_the_accel_ball_certificate_reads_the_balls_radius_and_growth",),
           sweep_spec="accel-ball"),
    Mutant("accel_ball_clock_check", "model/spec.py",
           '        if spec.network.clock != "synchronised" and spec.method == "proposed":\n',
           "        if False:\n",
           "loader: accel_ball accepted with unsynchronised clocks (an early stamp moves the centre)",
           "assumption", tests=(_KILLS + "test_the_loader_refuses_accel_ball_with_unsynchronised_clocks",)),
    Mutant("delay_map_envelope", "model/delay_map.py",
           "self.values[np.maximum(idx - 1, 0)]), low\n",
           "self.values[np.maximum(idx, 0)]), low\n",
           "isotonic delay map: the upper envelope is the query's own block mean (not the block below)",
           "statistical", tests=_ISO,
           sweep_spec="channel-degrading"),
    Mutant("loss_runs_prior", "model/loss_runs.py",
           "    a, b = 1.0 + continuations, float(stops)\n",
           "    a, b = 1.0 + continuations, float(stops) + 1.0\n",
           "loss-run bound: the uniform Beta(1, 1) prior (one stop never seen: optimistic with few runs)",
           "statistical", tests=("tests/test_estimator.py::test_geometric_run_bound_is_exact_with_few_runs",
                                 "tests/test_estimator.py::test_run_tail_bound_is_calibrated_at_30_runs"),
           sweep_spec="channel-degrading"),
    Mutant("hurry_pre_clear", "model/planner.py",
           "    keep = np.nonzero(ok & (pre_clear >= coarse.req - 1e-3))[0]\n",
           "    keep = np.nonzero(ok)[0]\n",
           "hurry family: re-timings kept without the clearance check up to their arrival",
           "liveness", tests=_HURRY),
    Mutant("hurry_claims_clearance", "model/planner.py",
           "                float(c1[0]), (0.0, 0.0, 0.0), blend_s, bool(ok1[0]), float(delay))\n",
           "                float(c1[0]) + 10.0, (0.0, 0.0, 0.0), blend_s, bool(ok1[0]), float(delay))\n",
           "hurry plan reports 10 m more clearance than it has (the e1 guard's d_best reads it)",
           "timing", tests=_HURRY),
    Mutant("e2_eps_family_only", "model/vehicle.py",
           "    eps_f = max(bound.bound_at_state(accel_mps2, jerk_mps3), "
           "bound.eps_at_state(accel_mps2, jerk_mps3))\n",
           "    eps_f = bound.eps_at_state(accel_mps2, jerk_mps3)\n",
           "quadrotor e2 certificate adds the flown family's error, not the controller's bound for the state",
           "safety", tests=_QUAD_EPS, sweep_spec="paper-3-quad"),
    Mutant("quad_accel_limit", "model/vehicle.py",
           "    if spec.follower_a_max_mps2 > lim.planner_mps2 + 1e-9:\n",
           "    if spec.follower_a_max_mps2 > 2 * lim.planner_mps2 + 1e-9:\n",
           "quadrotor: a_F,max up to twice the flyable limit accepted (escapes the vehicle cannot fly)",
           "assumption", tests=("tests/test_quadrotor.py",)),
    Mutant("monitor_margin", "mavlink_bridge/monitor.py",
           "spec.s_bar_m + monitor_tracking_error_m(spec), prediction_set, geofence)\n",
           "spec.s_bar_m, prediction_set, geofence)\n",
           "runtime monitor checks a clearance of s_bar, without the tracking error the certificates add",
           "safety", tests=_QUAD_EPS),
    Mutant("box_threshold_closure", "proofs/box_z3.py",
           'P("e_bar") < closure + eps, (s,)',
           'P("e_bar") < closure / 2 + eps, (s,)',
           "box threshold formula with half the escape closure (the box proves what the point refutes)",
           "prover", tests=("tests/test_boxes.py",)),
    Mutant("caller_lipschitz_cruise", "model/simulator.py",
           "        lip = event_lipschitz_mps(spec.follower_v_max_mps, f.pset, spec.horizon_s)\n",
           "        lip = event_lipschitz_mps(spec.follower_cruise_mps, f.pset, spec.horizon_s)\n",
           "caller: the simulator's event search bounded with the cruise speed, not v_F,max",
           "safety"),
    Mutant("caller_schedule_tolerance", "model/rules.py",
           "        deviation_tolerance_m=spec.deviation_tolerance_m, min_spacing_s=",
           "        deviation_tolerance_m=0.0, min_spacing_s=",
           "caller: the schedule's sets not inflated by the on-track tolerance (set_nesting assumed it)",
           "safety", tests=_INV),
    # ---- session 8: code with no mutation point yet (the relax edge and its back-off, the
    # minimum-time run, the burst model's run bound, the fade predictor's direction after a gap,
    # the compiled event kernel's acceleration ball)
    Mutant("relax_clear_floor", "model/protocol.py",
           "    return sp.And(d_best > s_bar + e_bar,\n",
           "    return sp.And(sp.true,\n",
           "relax installs a candidate without e1's certificate d_best > s_bar + e_bar (only 'no closer "
           "than the plan flown')", "safety",
           tests=("tests/test_liveness.py::test_relax_edge_installs_only_a_conflict_free_certified_faster_plan",)),
    Mutant("relax_backoff_reset", "model/protocol.py",
           '(("t_relax", (1 - tried) * t_relax + tried * (t + dt_relax)),)',
           '(("t_relax", (1 - tried) * t_relax + tried * t),)',
           "relax back-off: a failed attempt waits 0 s (a planner call at every receipt again)", "liveness",
           tests=("tests/test_liveness.py::test_relax_attempts_are_spaced_by_the_back_off_and_change_no_plan",)),
    Mutant("relax_backoff_guard", "model/protocol.py",
           "gain >= dt_gain, t >= t_relax,\n",
           "gain >= dt_gain,\n",
           "relax guard without t >= t_relax (rules.receipt_signals' pre-filter is the guard itself, "
           "so a candidate is planned at every receipt again)", "liveness",
           tests=("tests/test_liveness.py::test_every_relax_edge_waits_for_the_back_off_and_every_data_edge_sets_it",
                  "tests/test_liveness.py::test_the_relax_pre_filter_is_the_automatons_guard",
                  "tests/test_liveness.py::test_relax_attempts_are_spaced_by_the_back_off_and_change_no_plan")),
    Mutant("min_time_pre_clear", "model/planner_moves.py",
           "    keep = np.nonzero(ok & (pre_clear >= coarse.req - 1e-3))[0]\n",
           "    keep = np.nonzero(ok)[0]\n",
           "minimum-time runs kept without the clearance check up to their arrival", "liveness",
           tests=("tests/test_liveness.py::test_a_minimum_time_run_keeps_the_path_and_the_limits_and_arrives_when_it_says",
                  "tests/test_liveness.py::test_a_minimum_time_run_beats_the_hurry_where_the_destination_is_clear_only_early",
                  "tests/test_liveness.py::test_every_minimum_time_run_offered_keeps_the_clearance_up_to_its_own_arrival")),
    Mutant("burst_run_quantile", "model/burst_model.py",
           "        if tail <= alpha:  # P(L >= k + 1) <= alpha: P(L > k) <= alpha\n",
           "        if tail <= 4 * alpha:  # P(L >= k + 1) <= alpha: P(L > k) <= alpha\n",
           "burst model: the run bound at 4 alpha (delta_max(t) too small)", "statistical",
           tests=("tests/test_estimator.py::test_run_quantile_is_the_least_k_of_the_exact_tail",
                  "tests/test_estimator.py::test_burst_model_bound_is_calibrated_and_tight_on_unshadowed_channels"),
           sweep_spec="channel-degrading"),
    Mutant("fade_gap_direction", "model/fade_predictor.py",
           "        return min(g, 0.0) if t_next - self.t_last > FADE_GAP * self.spacing_s else g\n",
           "        return g\n",
           "fade predictor may raise the fade after a gap (a loss is evidence of a deep fade)", "statistical",
           tests=("tests/test_estimator.py::test_fade_predictor_never_raises_the_fade_after_a_gap",),
           sweep_spec="channel-degrading"),
    Mutant("compiled_accel_radius", "model/compiled_crossing.py",
           "(ps[6] + 0.5 * ps[10] * tau ** 2)",
           "(ps[6] + 0.25 * ps[10] * tau ** 2)",
           "compiled event kernel: the acceleration ball's radius a_L tau^2 / 4 (the Python set's is / 2)",
           "safety", tests=("tests/test_engine_caches.py::test_compiled_event_search_equals_first_crossing",),
           sweep_spec="accel-ball"),
    # ---- session 9: the relax's on-time tier, its pre-filter, the return onto the interrupted plan
    Mutant("relax_on_time_floor", "model/protocol.py",
           "    return sp.And(d_best > s_bar + e_bar,\n",
           "    return sp.And(sp.Or(d_best > s_bar + e_bar, on_time),\n",
           "relax on-time tier without the floor d_best > s_bar + e_bar (an on-time candidate installed "
           "whatever its clearance)", "safety",
           tests=(_KILLS + "test_plan_installed_reads_every_action_that_installs_a_plan_and_the_relax_"
                  "certificate",)),
    Mutant("relax_on_time_flipped", "model/protocol.py",
           "    on_time = sp.And(a_best <= t_due, a_plan > t_due)\n",
           "    on_time = sp.And(a_best >= t_due, a_plan > t_due)\n",
           "relax on-time tier: a candidate arriving after the deadline counts as on time", "liveness",
           tests=("tests/test_liveness.py::test_a_relax_to_an_on_time_plan_may_replace_a_late_one_with_the_rules_clearance",)),
    Mutant("relax_on_time_plan_late", "model/protocol.py",
           "    on_time = sp.And(a_best <= t_due, a_plan > t_due)\n",
           "    on_time = a_best <= t_due\n",
           "relax on-time tier without 'the plan flown is late' (an on-time plan traded for a less clear "
           "on-time one)", "liveness",
           tests=("tests/test_liveness.py::test_a_relax_to_an_on_time_plan_may_replace_a_late_one_with_the_rules_clearance",)),
    Mutant("relax_prefilter_permissive", "model/rules.py",
           "    vals[\"gain\"] = _late_by_s(f, t)\n    return bool(fn(*(vals[n] for n in names)))\n",
           "    vals[\"gain\"] = _late_by_s(f, t)\n    return True\n",
           "relax pre-filter passes every receipt its first (gain-free) test passes (more planner calls "
           "and back-offs)", "liveness",
           tests=("tests/test_liveness.py::test_the_relax_pre_filter_is_the_automatons_guard",)),
    Mutant("relax_prefilter_strict", "model/rules.py",
           '_PERMISSIVE_CANDIDATE = {"d_best": INF, "t_free": INF, "a_best": -INF}\n',
           '_PERMISSIVE_CANDIDATE = {"d_best": INF, "t_free": INF, "a_best": INF}\n',
           "relax pre-filter assumes the candidate arrives never (the on-time tier never reached)",
           "liveness", tests=("tests/test_liveness.py::test_the_relax_pre_filter_is_the_automatons_guard",),
           equivalent="the pre-filter's d_best = inf already satisfies the relax clearance's first "
                      "disjunct (d_best > s_bar + 2 e_bar), so a_best never decides it (survived "
                      "test_the_relax_pre_filter_is_the_automatons_guard, 200 examples)"),
    Mutant("resume_claims_clearance", "model/planner_moves.py",
           "rejoin, float(clear[i]),\n",
           "rejoin, float(\"inf\"),\n",
           "return onto the interrupted plan reports unbounded clearance (the return guard's d_best > "
           "s_bar + e_bar bypassed)", "safety",
           tests=(_KILLS + "test_a_return_onto_the_interrupted_plan_reports_the_clearance_it_keeps",)
           + _RESUME),
    Mutant("resume_unscored", "model/planner_moves.py",
           "            for i in np.nonzero(ok)[0][:_RESUME_TRIES]:\n",
           "            for i in range(len(ok))[:_RESUME_TRIES]:\n",
           "return onto the interrupted plan offered without the grid's scoring (clearance, limits, "
           "geofence) - only _flyable and the guard left: the two shortest hand-overs are offered "
           "whatever their score, _flyable refuses most, fewer returns (liveness). No safety rule: "
           "_flyable certifies v_F,max / a_F,max on the flown plan, the clearance reported is the "
           "grid's own (true), the guard's t_free is the event search on the candidate, and a "
           "Blend is a convex combination of the braked escape (a prefix of the escape's trace) "
           "and the interrupted plan's trace, so it stays in any convex geofence both stay in",
           "liveness", tests=_RESUME),
    Mutant("resume_not_flyable", "model/planner.py",
           "        q = _flyable(cands[i], limits, t_now_s)\n",
           "        q = cands[i]\n",
           "plan_evasive's choice (_best_plan, lazy flyability) skips _flyable: the chosen plan, the "
           "returns from an escape included, uncertified for v_F,max / a_F,max between grid samples "
           "(session 11: main moved the call the session-9 mutant removed into the reference loop "
           "_best_plan_sequential, which only NaN keys reach)", "safety",
           tests=(_KILLS + "test_the_plan_chosen_from_an_escape_with_an_interrupted_plan_keeps_the_limits",)
           + _RESUME, sweep_runs=16),  # (the 13th quick run flies a return at 14.24 > a_F,max 14)
    Mutant("interrupted_kept", "model/rules.py",
           "plan.kind == \"emergency\" \\\n        else None\n",
           "plan.kind == \"emergency\" \\\n        else f.interrupted\n",
           "an interrupted plan outlives its escape (a later escape may hand back onto a stale plan)",
           "liveness",
           tests=(_KILLS + "test_the_interrupted_plan_is_the_one_the_running_escape_interrupted",)),
    # ---- session 10: planner moves whose plans claim what they do not keep; the sweep's plan
    # contract (proofs/call_contracts.plan_claim_problems) recomputes every installed plan's claims
    Mutant("flyable_accel_slack", "model/planner.py",
           "                         limits.v_max_mps, limits.a_max_mps2):\n",
           "                         limits.v_max_mps, 1.05 * limits.a_max_mps2):\n",
           "_flyable's certified limits check with 5 % slack on a_F,max (plans the vehicle cannot fly "
           "pass as feasible)", "safety",
           tests=(_KILLS + "test_the_plan_chosen_from_an_escape_with_an_interrupted_plan_keeps_the_limits",),
           sweep_runs=16),
    Mutant("resume_unshifted", "model/planner_moves.py",
           " if shift > 0 else target\n",
           " if shift < 0 else target\n",
           "return onto the interrupted plan scored shifted in time but flown unshifted (its clearance "
           "and limits are another trajectory's): _flyable refuses most (fewer returns); one it passes "
           "is within v_F,max / a_F,max (certified on the flown plan) and in the geofence (a convex "
           "combination of the braked escape and the interrupted plan) but may claim a clearance it "
           "does not keep, which the guard's t_free (the event search on the flown plan) and e2 "
           "cover (the plan contract refuses an overstatement above (v_F + v_L) dt / 2)",
           "timing", tests=_RESUME),
    Mutant("emergency_always_certified", "model/planner.py",
           "    return Plan(traj, \"emergency\", np.inf, np.nan, (0.0, 0.0, 0.0), 0.0, certified)\n",
           "    return Plan(traj, \"emergency\", np.inf, np.nan, (0.0, 0.0, 0.0), 0.0, True)\n",
           "e2 escape reported certified when no flee direction is (a re-aim is installed uncertified)",
           "safety", tests=_INV),
    # ---- session 13: a return's (and a relax's) request lead with room for one retry
    Mutant("return_lead_room_guard", "model/protocol.py",
           "    return ((t_free >= room, fx.return_lead), (sp.And(t_free >= need, t_free < room), None))\n",
           "    return ((t_free >= need, fx.return_lead), (sp.And(t_free >= need, t_free < room), None))\n",
           "a return (or relax) with the longer request lead accepted when its first event leaves only "
           "(4)'s lead + spacing (t_free < return lead + dt_min: the request would be due in the past)",
           "timing", tests=(_KILLS + _ROOM_KILL, _ROOM)),
    Mutant("return_lead_short", "model/protocol.py",
           'return_lead=(exact(p["request_lead_tau"]) + exact(p["retry_room_tau"])) * tau_max,',
           'return_lead=(exact(p["request_lead_tau"]) - exact(p["retry_room_tau"])) * tau_max,',
           "the return lead below (4)'s 2 tau_max (0 tau_max: the data for t_1 cannot arrive in time); "
           "timeliness reads every scheduling edge's own lead", "timing", tests=(_KILLS + _ROOM_KILL, _ROOM)),
    Mutant("schedule_ignores_edge_lead", "model/rules.py",
           '    lead_req = own["lead_request"] if "lead_request" in own else w.factor_s("request_lead")\n',
           '    lead_req = w.factor_s("request_lead")\n',
           "rules.a_schedule takes (4)'s lead whatever edge fires: the automaton states a longer lead on "
           "a return than the simulator uses (the proofs read one lead, the run flies another)",
           "liveness", tests=(_ROOM,)),
    # ---- declared equivalent (run only without --quick, to confirm)
    Mutant("imminent_e2_flag", "model/events.py",
           "    return d <= s_bar_m + e_bar_m, d\n",
           "    return d <= s_bar_m, d\n",
           "imminent_e2's flag", "safety",
           equivalent="its only caller (rules.receipt_signals) discards the flag and passes d_now "
                      "to the automaton's guard, which decides eqn (7)"),
    Mutant("data_e2_priority", "model/protocol.py",
           '                  actions=(take, "plan_emergency") + extra, priority=1,\n',
           '                  actions=(take, "plan_emergency") + extra, priority=4,\n',
           "priority of eqn (7)'s edge among the ?data edges", "safety",
           equivalent="the three ?data guards of a tracking location (e2, e1, data) are pairwise "
                      "disjoint (d_now <= / > s_bar + e_bar; d_best <= / >; conflict and may_replan "
                      "or not), so at most one is enabled and priority never decides"),
)


# --------------------------------------------------------------------------- sources
def _package_dir(top: str) -> Path:
    import importlib

    mod = importlib.import_module(PACKAGES[top])
    return Path(mod.__file__).resolve().parent


def source_file(rel: str) -> Path:
    """The installed file for a repository path ("model/events.py" -> .../model/events.py)."""
    top, _, rest = rel.partition("/")
    if top not in PACKAGES or top == "ebca":
        raise ValueError(f"{rel}: not in a sub-package of ebca ({', '.join(PACKAGES)[:-6]})")
    return _package_dir(top) / rest


def repository_root() -> Path | None:
    """The repository (where tests/ lives) when ebca runs from a checkout, else None."""
    root = _package_dir("proofs").parent
    return root if (root / "tests").is_dir() and (root / "pyproject.toml").is_file() else None


def snippet_problems(mutants: tuple[Mutant, ...] = MUTANTS, root: Path | None = None) -> list[str]:
    """Every declared snippet must occur exactly once in its file, and differ from its
    replacement; names unique; kinds known. An empty list means the declarations are valid."""
    out = []
    seen = set()
    for m in mutants:
        if m.name in seen:
            out.append(f"{m.name}: duplicate name")
        seen.add(m.name)
        if m.kind not in KINDS:
            out.append(f"{m.name}: kind {m.kind!r} not in {KINDS}")
        if m.snippet == m.replacement:
            out.append(f"{m.name}: the replacement equals the snippet")
        path = (root / m.file) if root is not None else source_file(m.file)
        n = path.read_text().count(m.snippet) if path.is_file() else -1
        if n != 1:
            out.append(f"{m.name}: snippet found {n} times in {m.file} (expected exactly once)")
    return out


def _ignore(_dir: str, names: list[str]) -> set[str]:
    return {n for n in names if n in ("__pycache__", ".pytest_cache", ".hypothesis") or n.endswith(".pyc")}


@contextmanager
def source_copy(with_tests: bool = True) -> Iterator[Path]:
    """A temporary copy of the sources in the repository's layout (model/, proofs/, ...,
    tests/, pyproject.toml) and an importable `pkg/ebca` (ebca's own modules, symlinks to
    the sub-packages).
    Run code from it with PYTHONPATH=<copy>/pkg:<copy> (see `_env`)."""
    tmp = Path(tempfile.mkdtemp(prefix="ebca-mutation-"))
    try:
        pkg = tmp / "pkg" / "ebca"
        # the top package's own modules (cli.py, ...) go straight into pkg/ebca: a folder
        # named ebca in the working directory would shadow pkg/ and let the installed
        # sub-packages be imported instead of the copy's
        shutil.copytree(_package_dir("ebca"), pkg, ignore=lambda d, n: _ignore(d, n) | set(PACKAGES))
        for top in PACKAGES:
            if top != "ebca":
                shutil.copytree(_package_dir(top), tmp / top, ignore=_ignore)
                (pkg / top).symlink_to(tmp / top, target_is_directory=True)
        repo = repository_root()
        if with_tests and repo is not None:
            shutil.copytree(repo / "tests", tmp / "tests", ignore=_ignore)
            shutil.copy2(repo / "pyproject.toml", tmp / "pyproject.toml")
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextmanager
def applied(copy: Path, mutant: Mutant) -> Iterator[Path]:
    """The mutant written into the copy's file, the original restored afterwards."""
    path = copy / mutant.file
    original = path.read_text()
    if original.count(mutant.snippet) != 1:
        raise ValueError(f"{mutant.name}: snippet not found exactly once in {mutant.file}")
    path.write_text(original.replace(mutant.snippet, mutant.replacement))
    try:
        yield path
    finally:
        path.write_text(original)


def _env(copy: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(copy / "pkg"), str(copy)])
    env["PYTHONDONTWRITEBYTECODE"] = "1"  # no stale bytecode between a mutant and its revert
    env.setdefault("EBCA_INVARIANT_EXAMPLES", INVARIANT_EXAMPLES)
    env.setdefault("NUMBA_CACHE_DIR", str(Path(tempfile.gettempdir()) / "ebca-mutation-numba"))
    return env


# --------------------------------------------------------------------------- detector specs
def _paper3_dict(quad: bool = False) -> dict[str, Any]:
    import tomllib

    from ebca.spec import SCENARIOS

    return tomllib.loads((SCENARIOS / ("paper-3-quad.toml" if quad else "paper-3.toml")).read_text())


def detector_spec(name: str):
    """A shipped scenario by name, or one of EXTRA_SPECS / REFUSED_SPECS (the latter raise
    SpecError unless a mutant broke the loader's check)."""
    from ebca.model.planner import escape_closure_m
    from ebca.model.spec import load_spec, parse_spec
    from ebca.spec import SCENARIOS

    if name not in EXTRA_SPECS + REFUSED_SPECS:
        return load_spec(SCENARIOS / f"{name}.toml")
    if name == "quad-over-limit":
        from ebca.model.vehicle import derived_accel_limits

        d = _paper3_dict(quad=True)
        base = load_spec(SCENARIOS / "paper-3-quad.toml")
        lim = derived_accel_limits(base.follower_quadrotor, base.follower_v_max_mps)
        d["follower"]["a_max_mps2"] = 1.5 * lim.planner_mps2
        return parse_spec(d, name)
    d = _paper3_dict()
    if name == "paper-3-lossy":
        d["network"].update(loss_probability=0.1, seed=3)
        return parse_spec(d, name)
    if name == "paper-3-tight":
        f, lead = d["follower"], d["leader"]
        c = escape_closure_m(lead["v_max_mps"], f["v_max_mps"], f["a_max_mps2"])
        d["safety"].update(tracking_error_bound_m=0.05, e_bar_m=c + 0.05 - 0.001)
        return parse_spec(d, name)
    d["scenario"]["prediction_set"] = "accel_ball"
    d["leader"]["a_max_mps2"] = 2.0
    del d["leader"]["actual"]
    if name == "accel-ball-unsync":
        d["network"]["clock"] = "unsynchronised"
    return parse_spec(d, name)


def _box_at_point(spec, net) -> dict[str, str]:
    """proofs/box_z3's formulas decided at the spec's own numbers (a box of delta_max alone,
    which none of them reads: every number exact), so a mutant of a formula there shows as a
    verdict that differs from the baseline's (and from the point obligation's)."""
    from .box_z3 import FORMULAS, box_formula, decide_formula

    out = {}
    for ob in FORMULAS:
        f = box_formula(ob, spec, net)
        if isinstance(f, str):
            continue
        dm = float(spec.network.delta_max)
        out[f"box:{ob}"] = decide_formula(f, spec, {"delta_max": (dm, dm)}, max_depth=0, budget=4).verdict
    return out


def _monitor_margin(spec) -> str:
    """The runtime monitor (mavlink_bridge/monitor.py) must check what the automaton promises:
    a clearance of s_bar + the e2 certificate's tracking error from rest, no less (a laxer
    monitor passes setpoints the certificates did not cover) and no more than s_bar + e_bar
    (a plan in force keeps that much)."""
    from ebca.mavlink_bridge.monitor import RuntimeMonitor
    from ebca.model.vehicle import escape_tracking_error_m

    need = spec.s_bar_m + escape_tracking_error_m(spec, 0.0, 0.0)
    got = RuntimeMonitor.for_spec(spec).required_m
    return "proved" if need - 1e-12 <= got <= spec.s_bar_m + spec.e_bar_m + 1e-12 else \
        f"refuted (requires {got:.4f} m, the certificates {need:.4f} m)"


# --------------------------------------------------------------------------- detectors
@dataclass(frozen=True)
class Settings:
    specs: tuple[str, ...] = POINT_MASS_SPECS + EXTRA_SPECS + REFUSED_SPECS  # (a) discharge_all on these
    sweep_runs: int | None = None  # (b) None: the whole quick grid
    falsify_iterations: int = 2  # (b) after a clean sweep; 0: off
    falsify_population: int = 8
    tests: bool = True  # (c)
    timeout_s: float = 900.0  # per detector and mutant
    first_kill: bool = False  # stop at the first detector that kills (in the order a, b, c)

    @classmethod
    def quick(cls) -> Settings:
        return cls(specs=QUICK_SPECS + EXTRA_SPECS + REFUSED_SPECS, sweep_runs=6,
                    falsify_iterations=0, timeout_s=480.0, first_kill=True)


@dataclass
class Detection:
    killed: bool | None  # None: not run
    how: str = ""
    time_s: float = 0.0


@dataclass
class MutantResult:
    mutant: Mutant
    obligations: Detection
    sweep: Detection
    tests: Detection
    notes: list[str] = field(default_factory=list)

    @property
    def killed(self) -> bool:
        return bool(self.obligations.killed or self.sweep.killed or self.tests.killed)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["mutant"] = {k: v for k, v in asdict(self.mutant).items() if k not in ("snippet", "replacement")}
        d["killed"] = self.killed
        return d


def _sweep_order(advs: list) -> list[int]:
    """The order a budgeted sweep takes the quick grid's cases in: the largest delay and
    the losses first (what the method must absorb), the leader's own and switch motions
    before pursuits (a pursuit run costs ~10 times a switch run: the follower escapes and
    replans on every receipt), every case in the end."""
    rank = {"spec": 0, "switch": 1, "none": 2, "pursuit": 3}
    return sorted(range(len(advs)), key=lambda i: (
        -advs[i].delay_s, -(len(advs[i].lost_data) + len(advs[i].lost_requests)),
        rank.get(advs[i].deviation, 4), i))


def worker(mode: str, specs: list[str], sweep_runs: int | None, falsify_iterations: int,
           falsify_population: int) -> dict[str, Any]:
    """Run in the copy's subprocess: (a) verdicts per spec and obligation, or (b) the sweep
    (each grid run also printed as it ends, so a timeout keeps what was done)."""
    from ebca.model.protocol import build_network

    if mode == "obligations":
        from ebca.model.spec import SpecError
        from ebca.proofs.obligations import discharge_all

        out: dict[str, Any] = {}
        for name in specs:
            try:
                spec = detector_spec(name)
            except SpecError as exc:
                out[name] = {"(load)": "refused" if name in REFUSED_SPECS else f"refused: {exc}"}
                continue
            if name in REFUSED_SPECS:
                out[name] = {"(load)": "loaded (the loader's check is gone)"}
                continue
            if name in ASSUMPTION_ONLY_SPECS:
                from ebca.proofs.assumptions import assumption_certificates

                out[name] = {c.obligation: c.verdict for c in assumption_certificates(spec)}
                continue
            try:
                net = build_network(spec)
                out[name] = {c.obligation: c.verdict for c in discharge_all(spec, net)}
                out[name]["monitor_margin"] = _monitor_margin(spec)
                if name in BOX_SPECS:
                    out[name].update(_box_at_point(spec, net))
            except Exception as exc:  # the prover crashing is a detection
                out[name] = {"(crash)": f"{type(exc).__name__}: {exc}"}
        return out
    from ebca.proofs.call_contracts import watched_run
    from ebca.proofs.exhaustive import Grid, adversaries, run_one

    spec = detector_spec(specs[0])
    # the calls of the functions the prover reads, in one run of the spec (proofs/call_contracts.py)
    watch = watched_run(spec)
    if watch.mismatches:
        return {"violated": True, "runs": 1, "how": f"call contract ({sum(watch.calls.values())} calls "
                f"watched): {watch.mismatches[0]}"}
    advs = adversaries(spec, Grid.quick())
    order = _sweep_order(advs)[: sweep_runs or None]
    runs, min_sep = 0, float("inf")
    for i in order:
        r = run_one((i, spec, advs[i], {}))
        runs += 1
        print(f"@run {runs} {r.min_separation_m:.4f}", flush=True)
        if r.error is not None or not r.collision_free:
            what = r.error or (f"s < s_bar from t = {r.first_violation_s:.3f} s "
                               f"(min s {r.min_separation_m:.3f} m)")
            return {"violated": True, "runs": runs, "how": f"grid run {runs}: {what}; {advs[i].to_json()}"}
        min_sep = min(min_sep, r.min_separation_m)
    if falsify_iterations > 0:
        from ebca.proofs.falsify import SearchSettings, falsify

        f = falsify(spec, SearchSettings(iterations=falsify_iterations, population=falsify_population))
        if f.violated:
            return {"violated": True, "runs": runs + f.evaluations,
                    "how": f"falsifier: margin {f.best_margin_m:.3f} m after {f.evaluations} runs"}
        return {"violated": False, "runs": runs + f.evaluations,
                "how": f"{runs} grid + {f.evaluations} falsifier runs, min s {min_sep:.3f} m, "
                       f"falsifier margin {f.best_margin_m:+.3f} m"}
    return {"violated": False, "runs": runs, "how": f"{runs} grid runs, min s {min_sep:.3f} m"}


def _call_worker(copy: Path, timeout_s: float, *args) -> tuple[dict[str, Any] | None, str]:
    """The worker's result, or None and why: 'timeout ...' (undecided, with the grid runs
    done by then) or 'crash: ...' (a detection)."""
    code = ("import json, sys; from ebca.proofs.mutation import worker; "
            f"print('@@' + json.dumps(worker(*{args!r})))")
    try:
        p = subprocess.run([sys.executable, "-c", code], cwd=copy, env=_env(copy), capture_output=True,
                           text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        done = [ln for ln in out.splitlines() if ln.startswith("@run ")]
        return None, f"timeout after {timeout_s:.0f} s ({len(done)} grid runs done, none violating)"
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("@@")]
    if p.returncode != 0 or not lines:
        tail = (p.stderr.strip().splitlines() or ["(no output)"])[-1]
        return None, f"crash: {tail[:200]}"
    return json.loads(lines[-1][2:]), ""


def _obligations(copy: Path, s: Settings, baseline: dict[str, Any] | None,
                 specs: list[str]) -> tuple[Detection, dict]:
    t0 = time.perf_counter()
    got, err = _call_worker(copy, s.timeout_s, "obligations", specs, None, 0, 0)
    dt = time.perf_counter() - t0
    if got is None:
        if err.startswith("timeout"):
            return Detection(None, err, dt), {}
        return Detection(True, f"the prover fails to run ({err})", dt), {}
    if baseline is None:
        return Detection(None, "baseline", dt), got
    diffs = []
    for spec, verdicts in got.items():
        base = baseline.get(spec, {})
        for ob in sorted(set(verdicts) | set(base)):
            if verdicts.get(ob) != base.get(ob):
                diffs.append(f"{spec}: {ob} {base.get(ob, '-')} -> {verdicts.get(ob, '-')}")
    return Detection(bool(diffs), "; ".join(diffs[:3]) + (f" (+{len(diffs) - 3})" if len(diffs) > 3 else ""),
                     dt), got


def _sweep(copy: Path, m: Mutant, s: Settings) -> Detection:
    t0 = time.perf_counter()
    runs = s.sweep_runs if s.sweep_runs is None or m.sweep_runs is None else max(s.sweep_runs, m.sweep_runs)
    got, err = _call_worker(copy, s.timeout_s, "sweep", [m.sweep_spec], runs,
                            s.falsify_iterations, s.falsify_population)
    dt = time.perf_counter() - t0
    if got is None:
        return Detection(None if err.startswith("timeout") else True, f"{m.sweep_spec}: {err}", dt)
    return Detection(bool(got["violated"]), f"{m.sweep_spec}: {got['how']}", dt)


def _tests(copy: Path, m: Mutant, s: Settings) -> Detection:
    if not s.tests or not (copy / "tests").is_dir():
        return Detection(None, "not run")
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *m.tests]
    try:
        p = subprocess.run(cmd, cwd=copy, env=_env(copy), capture_output=True, text=True,
                           timeout=s.timeout_s)
    except subprocess.TimeoutExpired:  # undecided: on a loaded machine a slow run is no detection
        return Detection(None, f"timeout after {s.timeout_s:.0f} s", time.perf_counter() - t0)
    dt = time.perf_counter() - t0
    failed = [ln.split(" - ")[0] for ln in p.stdout.splitlines() if ln.startswith(("FAILED", "ERROR"))]
    last = (p.stdout.strip().splitlines() or [""])[-1]
    return Detection(p.returncode != 0, (failed[0] if failed else last)[:160], dt)


def _specs_for(settings: Settings, mutants) -> list[str]:
    return list(dict.fromkeys([*settings.specs, *(m.sweep_spec for m in mutants)]))


_BASE_TESTS: dict[tuple[str, ...], Detection] = {}


def _baseline_tests(copy: Path, m: Mutant, settings: Settings) -> Detection:
    """The mutant's test subset on the unmutated copy (cached per subset)."""
    if m.tests not in _BASE_TESTS:
        _BASE_TESTS[m.tests] = _tests(copy, replace(m, name="(unmutated)"), settings)
    return _BASE_TESTS[m.tests]


def _judge(copy: Path, m: Mutant, settings: Settings, base_verdicts: dict) -> MutantResult:
    with applied(copy, m):
        ob, _ = _obligations(copy, settings, base_verdicts, _specs_for(settings, [m]))
        if settings.first_kill and ob.killed:
            sw = Detection(None, "not run (killed by the obligations)")
        else:
            sw = _sweep(copy, m, settings) if m.kind != "prover" else \
                Detection(None, "the sweep runs no prover code")
        if settings.first_kill and (ob.killed or sw.killed):
            te = Detection(None, "not run (killed before)")
        else:
            te = _tests(copy, m, settings)
    if settings.first_kill and te.killed:  # (the up-front baseline skipped its tests: check here)
        base = _baseline_tests(copy, m, settings)
        if base.killed is not False:
            te = Detection(None, f"{te.how}; but the subset does not pass on the unmutated sources "
                                 f"({base.how})", te.time_s + base.time_s)
    r = MutantResult(m, ob, sw, te)
    if m.equivalent and r.killed:
        r.notes.append("declared equivalent but killed: the declaration is wrong")
    return r


def run_mutants(mutants: tuple[Mutant, ...], settings: Settings, *, jobs: int = 1, progress=None
                ) -> tuple[list[MutantResult], MutantResult]:
    """The unmutated sources first (each detector must pass there, or its kills mean
    nothing), then every mutant, each applied and reverted in a temporary copy (one copy
    per parallel job)."""
    from concurrent.futures import ThreadPoolExecutor

    bad = snippet_problems(mutants)
    if bad:
        raise ValueError("; ".join(bad))
    base_m = Mutant("(unmutated)", "", "", "-", "none", "safety",
                    tests=tuple(sorted({t for m in mutants for t in m.tests})))
    with source_copy(with_tests=settings.tests) as copy:
        def baseline_sweep(spec: str) -> Detection:  # (as many runs as the mutants on it get)
            runs = [m.sweep_runs for m in mutants if m.sweep_spec == spec and m.sweep_runs is not None]
            most = max(runs, default=None)
            return _sweep(copy, replace(base_m, sweep_spec=spec, sweep_runs=most), settings)

        with ThreadPoolExecutor(max_workers=max(jobs, 1)) as pool:
            f_ob = pool.submit(_obligations, copy, settings, None, _specs_for(settings, mutants))
            f_sw = [pool.submit(baseline_sweep, spec)
                    for spec in sorted({m.sweep_spec for m in mutants if m.kind != "prover"})]
            # first_kill: most mutants never reach (c), so each test subset is run on the
            # unmutated sources only when a mutant's run of it fails (_judge, lazily)
            f_te = None if settings.first_kill else pool.submit(_tests, copy, base_m, settings)
            base_ob, base_verdicts = f_ob.result()
            sweeps = [f.result() for f in f_sw]
            base = MutantResult(base_m, base_ob, Detection(
                any(d.killed for d in sweeps), "; ".join(d.how for d in sweeps),
                sum(d.time_s for d in sweeps)),
                f_te.result() if f_te is not None else Detection(None, "per subset, when a mutant fails it"))
    if progress:
        progress(base)
    results: dict[str, MutantResult] = {}
    queue = list(mutants)

    def run_queue() -> None:
        with source_copy(with_tests=settings.tests) as copy:
            while queue:
                m = queue.pop(0)
                results[m.name] = _judge(copy, m, settings, base_verdicts)
                if progress:
                    progress(results[m.name])

    with ThreadPoolExecutor(max_workers=max(jobs, 1)) as pool:
        for f in [pool.submit(run_queue) for _ in range(max(jobs, 1))]:
            f.result()
    return [results[m.name] for m in mutants], base


# --------------------------------------------------------------------------- report
def _mark(d: Detection) -> str:
    return "-" if d.killed is None else "KILL" if d.killed else "."


def format_table(results: list[MutantResult], base: MutantResult | None = None) -> str:
    rows = [("mutant", "kind", "oblig.", "sweep", "tests", "time", "what killed it / note")]
    for r in ([base] if base else []) + results:
        t = r.obligations.time_s + r.sweep.time_s + r.tests.time_s
        how = next((f"{k}: {d.how}" for k, d in (("oblig", r.obligations), ("sweep", r.sweep),
                                                  ("tests", r.tests)) if d.killed), "")
        if r.mutant.equivalent:
            how = ("equivalent: " + r.mutant.equivalent)[:110] if not r.killed else how
        elif not r.killed and r is not base:
            how = f"SURVIVES ({r.sweep.how})"[:110]
        if r is base:
            how = "baseline: " + "; ".join(f"{k} {'FAIL ' if d.killed else ''}{d.how}" for k, d in
                                           (("sweep", r.sweep), ("tests", r.tests)))[:200]
        rows.append((r.mutant.name, r.mutant.kind if r is not base else "-", _mark(r.obligations),
                     _mark(r.sweep), _mark(r.tests), f"{t:.0f} s", how))
    widths = [max(len(row[i]) for row in rows) for i in range(6)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row[:6], widths, strict=True)) + "  " + row[6]
                     for row in rows)


def score(results: list[MutantResult]) -> dict[str, Any]:
    """Kill counts over the non-equivalent mutants, overall and per detector; the
    safety-relevant survivors of obligations and sweep (findings)."""
    live = [r for r in results if not r.mutant.equivalent]
    safety = [r for r in live if r.mutant.safety]
    by = {k: sum(1 for r in live if getattr(r, k).killed) for k in ("obligations", "sweep", "tests")}
    return {
        "mutants": len(live), "equivalent": [r.mutant.name for r in results if r.mutant.equivalent],
        "killed": sum(r.killed for r in live), "by_detector": by,
        "safety": len(safety),
        "safety_killed_by_obligations_or_sweep": sum(bool(r.obligations.killed or r.sweep.killed)
                                                     for r in safety),
        "findings": [r.mutant.name for r in safety if not (r.obligations.killed or r.sweep.killed)
                     and r.sweep.killed is not None],
        "undecided": [r.mutant.name for r in live if not r.killed
                      and None in (r.obligations.killed, r.sweep.killed, r.tests.killed)],
        "survivors": [r.mutant.name for r in live if not r.killed],
    }
