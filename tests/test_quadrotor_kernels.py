"""The compiled quadrotor kernels compute what their Python source says (issue 9 item 8).

model/_jit.py compiles the closed loop (controller.fly_kernel: the cascade, the mixer, RK4 of
the rigid body) and the flatness map (flatness.flat_kernel) with numba where it is installed and
runs the same functions as plain Python where it is not. Both must give the same flights: on
random states, references, gains and winds the compiled kernels equal their interpreted
source bit for bit (no fastmath, no fused multiply-add, the same order of operations).
"""

from __future__ import annotations

import types

import numpy as np
import pytest
from ebca.model import _jit, controller, flatness, quadrotor
from ebca.model.controller import REF_COLUMNS, kernel_args
from ebca.model.quadrotor import QuadrotorParams, hover_speed_rps
from hypothesis import given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.skipif(not _jit.HAVE_NUMBA, reason="without numba only the Python path exists")

PARAMS = QuadrotorParams()
LAGGED = QuadrotorParams(motor_time_constant_s=0.02, n_min_rps=10.0)


def _python(kernel, **calls):
    """kernel's Python source run by the interpreter, the kernels it calls (name=kernel) too;
    the modules' globals are left alone, so the compiled kernels are not touched."""
    fn = kernel.py_func
    env = dict(fn.__globals__)
    env.update({name: _python(k) if hasattr(k, "py_func") else k for name, k in calls.items()})
    return types.FunctionType(fn.__code__, env, fn.__name__, fn.__defaults__, fn.__closure__)


_rk4 = _python(quadrotor.rk4_step, derivative=quadrotor.derivative)
FLY_PY = _python(controller.fly_kernel, rk4_step=_rk4)
FLAT_PY = _python(flatness.flat_kernel, _unit3=flatness._unit3, _no_attitude=flatness._no_attitude)


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


f = st.floats(-1.0, 1.0)
state = st.tuples(st.tuples(f, f, f), st.tuples(f, f, f), st.tuples(f, f, f, f).filter(
    lambda q: sum(x * x for x in q) > 1e-3), st.tuples(f, f, f), st.tuples(f, f, f, f))
reference = st.lists(st.tuples(*([st.floats(-3.0, 3.0)] * REF_COLUMNS)), min_size=1, max_size=4)


@settings(max_examples=40, deadline=None)
@given(state, reference, st.sampled_from([PARAMS, LAGGED]), st.tuples(f, f, f), st.booleans(),
       st.sampled_from([1, 2, 3]))
def test_compiled_closed_loop_equals_its_python_source(x, ref, p, wind, feedback, sub):
    pos, vel, q, w, n = x
    x0 = np.concatenate([np.array(pos) * 3.0, np.array(vel) * 2.0, unit(q), np.array(w) * 4.0,
                         hover_speed_rps(p) + 50.0 * np.array(n)])
    ref = np.array(ref, dtype=float)
    dt, _, gains, consts, minv, lo, hi, tt = kernel_args(p, wind_n=np.array(wind), feedback=feedback)
    got, sat = controller.fly_kernel(x0, dt, sub, ref, gains, consts, minv, lo, hi, tt)
    want, sat_py = FLY_PY(x0, dt, sub, ref, gains, consts, minv, lo, hi, tt)
    assert sat == sat_py
    assert np.array_equal(got, want), float(np.max(np.abs(got - want)))


def test_the_loop_saturates_in_the_compared_cases():
    """The comparison above reaches the clipping branches (a rotor at a limit, the tilt cone)."""
    x0 = quadrotor.hover_state(PARAMS, np.zeros(3))
    ref = np.zeros((3, REF_COLUMNS))
    ref[:, 0] = 3.0  # 3 m away: the position loop asks for more tilt than 60 deg
    args = kernel_args(PARAMS)
    got, sat = controller.fly_kernel(x0, args[0], args[1], ref, *args[2:])
    want, sat_py = FLY_PY(x0, args[0], args[1], ref, *args[2:])
    assert sat == sat_py == 3 and np.array_equal(got, want)


big = st.floats(-15.0, 15.0)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(*([big] * 9)), min_size=1, max_size=20))
def test_compiled_flatness_map_equals_its_python_source(rows):
    r = np.array(rows, dtype=float)
    acc, jerk, snap = r[:, 0:3], r[:, 3:6] * 10.0, r[:, 6:9] * 100.0
    args = flatness._args(PARAMS)
    got = flatness.flat_kernel(acc, jerk, snap, *args)
    want = FLAT_PY(acc, jerk, snap, *args)
    assert np.array_equal(got, want, equal_nan=True)
