"""The pursuit leader stepped in batches flies the same path as stepped one at a time."""

from __future__ import annotations

import numpy as np
from ebca.model.leader import LeaderMotion
from ebca.model.trajectory import Polyline
from hypothesis import given, settings
from hypothesis import strategies as st

coord = st.floats(-5.0, 5.0)
point = st.tuples(coord, coord, st.floats(0.0, 2.0))


def _step_by_step(leader: LeaderMotion, follower, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """The pursuit recursion as it was written before batching (the reference)."""
    ts, ps = [leader.switch_time_s], [leader.plan.position(leader.switch_time_s)]
    while ts[-1] < t_end:
        t0, p0 = ts[-1], ps[-1]
        d = follower.position(t0) - p0
        n = float(np.linalg.norm(d))
        step = leader.pursuit_speed_mps * leader.step_s
        ps.append(p0 + (d / n) * min(step, n) if n > 1e-12 else p0)
        ts.append(t0 + leader.step_s)
    return np.asarray(ts), np.asarray(ps)


@settings(max_examples=30)
@given(lead=st.lists(point, min_size=2, max_size=4), fol=st.lists(point, min_size=2, max_size=4),
       v_l=st.floats(0.1, 2.0), v_f=st.floats(0.1, 2.0), t_sw=st.floats(0.0, 2.0),
       queries=st.lists(st.floats(0.0, 2.5), min_size=1, max_size=6), batch=st.booleans())
def test_batched_pursuit_equals_the_step_by_step_recursion(lead, fol, v_l, v_f, t_sw, queries, batch):
    plan = Polyline(np.array(lead), v_l, 0.0)
    follower = Polyline(np.array(fol), v_f, 0.0)

    def fpos(t):
        return follower.position(t)

    if batch:
        fpos.batch = follower.position
    leader = LeaderMotion(plan, t_sw, pursuit_speed_mps=v_l, follower_position=fpos)
    for q in queries:  # any order and chunking of queries
        leader.positions(np.array([q]))
    t_end = max(queries)
    if not t_end > t_sw:  # never asked after the switch: no pursuit grid at all
        assert leader._n == 0
        return
    ref_t, ref_p = _step_by_step(leader, follower, t_end)
    n = leader._n
    got_t, got_p = leader._gt[:n], leader._gp[:n]
    assert n == len(ref_t) and np.array_equal(got_t, ref_t)  # same grid, ends where it ended
    assert np.allclose(got_p, ref_p, rtol=0.0, atol=1e-9)
    ts = np.linspace(0.0, t_end, 37)
    want = plan.position(ts)
    after = ts > t_sw
    for k in range(3):
        want[after, k] = np.interp(ts[after], ref_t, ref_p[:, k])
    assert np.allclose(leader.positions(ts), want, rtol=0.0, atol=1e-9)
