"""The per-user disk cache of the quadrotor's tracking-error tables (model/disk_cache.py)."""

from __future__ import annotations

import dataclasses
import json
import math
import struct

import pytest
from ebca.model import controller, disk_cache, vehicle
from ebca.model.controller import TrackingBound
from ebca.model.disk_cache import cache_key, cached, dataclass_codec, decode_array, encode_array, params_args
from ebca.model.quadrotor import QuadrotorParams
from ebca.model.spec import load_spec
from ebca.model.vehicle import LeaderBound
from ebca.spec import SCENARIOS
from hypothesis import given, settings
from hypothesis import strategies as st

_FLOAT_FIELDS = [f.name for f in dataclasses.fields(QuadrotorParams) if f.type == "float"]
_ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)


def _bits(x: float) -> bytes:
    """The float's bits (any nan as one: JSON keeps a nan a nan, not its payload)."""
    return b"nan" if math.isnan(x) else struct.pack("<d", x)


def _same(a, b) -> bool:
    """Equal field by field, floats bit for bit (-0.0 and subnormals included; a nan as a nan)."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        xs, ys = (x, y) if isinstance(x, tuple) else ((x,), (y,))
        if type(x) is not type(y) or len(xs) != len(ys):
            return False
        if any(_bits(float(u)) != _bits(float(v)) if isinstance(u, float) else u != v
               for u, v in zip(xs, ys, strict=True)):
            return False
    return True


@settings(max_examples=60)
@given(name=st.sampled_from(_FLOAT_FIELDS), value=st.floats(0.001, 1e4), v=st.floats(0.1, 10.0))
def test_a_changed_parameter_or_limit_gives_a_different_key(name, value, v) -> None:
    base = QuadrotorParams()
    changed = dataclasses.replace(base, **{name: value})
    args = {"params": params_args(base), "v_max_mps": v}
    same = {"params": params_args(dataclasses.replace(base)), "v_max_mps": v}
    assert cache_key("t", args) == cache_key("t", same)
    if getattr(base, name) != value:
        assert cache_key("t", args) != cache_key("t", {"params": params_args(changed), "v_max_mps": v})
    if v != 1.5:
        assert cache_key("t", args) != cache_key("t", {"params": params_args(base), "v_max_mps": 1.5})
    assert cache_key("t", args) != cache_key("u", args)


def test_the_key_carries_the_model_source_and_the_library_versions(monkeypatch) -> None:
    key = cache_key("t", {"x": 1.0})
    assert key["code"] == disk_cache.code_digest() and len(key["code"]) == 64
    assert {"numpy", "scipy", "control", "numba", "python"} <= set(key["libraries"])
    monkeypatch.setattr(disk_cache, "code_digest", lambda: "0" * 64)  # the model's code changed
    assert cache_key("t", {"x": 1.0}) != key


@settings(max_examples=80)
@given(eps=_ANY_FLOAT, cases=st.integers(0, 10**6), by_cut=st.lists(_ANY_FLOAT, max_size=9),
       pair=st.tuples(_ANY_FLOAT, _ANY_FLOAT))
def test_tables_round_trip_bit_for_bit(eps, cases, by_cut, pair) -> None:
    b = TrackingBound(eps, 0.5, -0.0, 1e-300, cases, 3, residual_by_cut_m=tuple(by_cut),
                      family_wind_by_cut_m=tuple(reversed(by_cut)))
    enc, dec = dataclass_codec(TrackingBound)
    assert _same(dec(json.loads(json.dumps(enc(b)))), b)
    lb = LeaderBound(*([eps] * 8), pair, *([eps] * 4), cases, 0, "causal")
    enc, dec = dataclass_codec(LeaderBound)
    assert _same(dec(json.loads(json.dumps(enc(lb)))), lb)


def _corruptions(path, good: str) -> list[str]:
    doc = json.loads(good)
    wrong_key = json.loads(good)
    wrong_key["key"]["args"]["x"] = 2.0
    missing = json.loads(good)
    del missing["value"]["eps_m"]
    wrong_type = json.loads(good)
    wrong_type["value"]["cases"] = 1.5
    extra = json.loads(good)
    extra["value"]["new_field"] = 1.0
    return ["", "{", good[: len(good) // 2], "[]", json.dumps({"key": doc["key"]}), json.dumps(wrong_key),
            json.dumps(missing), json.dumps(wrong_type), json.dumps(extra), "\x00\xff" * 10]


def test_a_corrupt_foreign_or_stale_file_is_recomputed_and_rewritten(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(disk_cache.ENV, str(tmp_path))
    enc, dec = dataclass_codec(TrackingBound)
    calls = []

    def compute() -> TrackingBound:
        calls.append(1)
        return TrackingBound(0.25, 0.125, 0.5, 0.0625, 7, 0, cut_accels_mps2=(1.0, math.inf))

    first = cached("t", {"x": 1.0}, compute, enc, dec)
    (path,) = list(tmp_path.glob("t-*.json"))
    good = path.read_text()
    assert cached("t", {"x": 1.0}, compute, enc, dec) == first and len(calls) == 1  # a hit
    for k, bad in enumerate(_corruptions(path, good)):
        path.write_text(bad)
        assert cached("t", {"x": 1.0}, compute, enc, dec) == first
        assert len(calls) == 2 + k, f"corruption {k} was trusted"
        assert path.read_text() == good  # rewritten whole
    assert not list(tmp_path.glob("*.tmp"))


def test_an_unwritable_or_disabled_cache_still_computes(tmp_path, monkeypatch) -> None:
    enc, dec = dataclass_codec(TrackingBound)
    value = TrackingBound(1.0, 0.0, 0.0, 0.0, 1, 0)
    monkeypatch.setenv(disk_cache.ENV, "off")
    assert cached("t", {}, lambda: value, enc, dec) == value
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv(disk_cache.ENV, str(blocker / "sub"))  # a folder under a file: cannot be made
    assert cached("t", {}, lambda: value, enc, dec) == value


def test_the_cached_tracking_tables_equal_the_computed_ones(tmp_path, monkeypatch) -> None:
    """The follower's windy bound and the leader's bound, computed, written, then read by a 'new
    process' (the in-process memo cleared, the computation forbidden) equal the direct computation."""
    monkeypatch.setenv(disk_cache.ENV, str(tmp_path))
    spec = load_spec(SCENARIOS / "paper-3-quad.toml")
    pf, pl = spec.follower_quadrotor, spec.leader_quadrotor
    vf, af, vl = spec.follower_v_max_mps, spec.follower_a_max_mps2, spec.leader_v_max_mps
    direct_f = controller.compute_tracking_bound(pf, float(vf), float(af))
    direct_l = vehicle.compute_leader_bound(pl, float(vl))
    controller._bound_cached.cache_clear()
    vehicle._leader_bound_cached.cache_clear()
    monkeypatch.setattr(controller, "compute_tracking_bound", lambda *a: direct_f)  # the miss: stored
    monkeypatch.setattr(vehicle, "compute_leader_bound", lambda *a: direct_l)
    controller.tracking_error_bound(pf, vf, af)
    vehicle.leader_bound(pl, vl)
    # the two tables (the controller design and the gains the direct computation read are cached too)
    assert len(list(tmp_path.glob("tracking_bound-*.json")) + list(tmp_path.glob("leader_bound-*.json"))) == 2
    controller._bound_cached.cache_clear()
    vehicle._leader_bound_cached.cache_clear()

    def forbidden(*a):
        raise AssertionError("recomputed although cached")

    monkeypatch.setattr(controller, "compute_tracking_bound", forbidden)
    monkeypatch.setattr(vehicle, "compute_leader_bound", forbidden)
    read_f, read_l = controller.tracking_error_bound(pf, vf, af), vehicle.leader_bound(pl, vl)
    assert _same(read_f, direct_f) and _same(read_l, direct_l)
    assert read_f.wind_cases == 700 and read_f.eps_m == direct_f.eps_m
    controller._bound_cached.cache_clear()
    vehicle._leader_bound_cached.cache_clear()
    with pytest.raises(AssertionError, match="recomputed"):  # another parameter set is a miss
        controller.tracking_error_bound(dataclasses.replace(pf, mass_kg=pf.mass_kg * 1.01), vf, af)
    controller._bound_cached.cache_clear()


def test_the_cache_folder_is_pruned_to_its_newest_files(tmp_path, monkeypatch) -> None:
    import os

    monkeypatch.setenv(disk_cache.ENV, str(tmp_path))
    monkeypatch.setattr(disk_cache, "MAX_FILES", 5)
    enc, dec = dataclass_codec(TrackingBound)
    for k in range(9):
        cached("t", {"k": k}, lambda k=k: TrackingBound(float(k), 0.0, 0.0, 0.0, k, 0), enc, dec)
        written = disk_cache._file_for(cache_key("t", {"k": k}), tmp_path)
        os.utime(written, (1e9 + k, 1e9 + k))  # distinct, increasing write times
    files = list(tmp_path.glob("t-*.json"))
    assert len(files) == 5
    kept = sorted(json.loads(f.read_text())["value"]["cases"] for f in files)
    assert kept == [4, 5, 6, 7, 8]


def _same_array(a, b) -> bool:
    """Same dtype, shape and bits (a nan as a nan), real and imaginary parts."""
    import numpy as np

    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    parts = (np.real, np.imag) if a.dtype.kind == "c" else (np.real,)
    return all(_bits(float(u)) == _bits(float(v)) for f in parts for u, v in zip(f(a).ravel(), f(b).ravel(),
                                                                                strict=True))


@settings(max_examples=60)
@given(re=st.lists(_ANY_FLOAT, min_size=0, max_size=12), im=st.lists(_ANY_FLOAT, min_size=12, max_size=12),
       complex_=st.booleans(), rows=st.sampled_from([1, 2, 3]))
def test_arrays_round_trip_bit_for_bit(re, im, complex_, rows) -> None:
    import numpy as np

    a = np.array(re[: len(re) // rows * rows], dtype=float).reshape(rows, -1)
    if complex_:
        c = np.empty(a.shape, dtype=complex)
        c.real, c.imag = a, np.array(im[: a.size], dtype=float).reshape(a.shape)
        a = c
    back = decode_array(json.loads(json.dumps(encode_array(a))))
    assert _same_array(back, a)
    for bad in ({**encode_array(a), "dtype": "int64"}, {**encode_array(a), "shape": [a.size + 1]},
                {k: v for k, v in encode_array(a).items() if k != "real"}):
        with pytest.raises(ValueError):
            decode_array(json.loads(json.dumps(bad)))


def test_the_cached_controller_design_and_gains_equal_the_computed_ones(tmp_path, monkeypatch) -> None:
    """design_controller, l1_gain_force_to_position and step_response_bound_s read back from the disk
    (the in-process memo cleared, the computation forbidden) equal the direct computation bit for bit;
    and such a process never imports python-control for them."""
    import subprocess
    import sys

    monkeypatch.setenv(disk_cache.ENV, str(tmp_path))
    p = load_spec(SCENARIOS / "paper-3-quad.toml").follower_quadrotor
    memos = (controller._design_cached, controller._l1_gain_cached, controller._step_bound_cached)
    direct = (controller.compute_controller_design(p), controller.compute_l1_gain_force_to_position(p),
              controller.compute_step_response_bound_s(p))
    for m in memos:
        m.cache_clear()
    got = (controller.design_controller(p), controller.l1_gain_force_to_position(p),
           controller.step_response_bound_s(p))  # misses: computed and stored
    for m in memos:
        m.cache_clear()

    def forbidden(*a):
        raise AssertionError("recomputed although cached")

    for name in ("compute_controller_design", "compute_l1_gain_force_to_position",
                 "compute_step_response_bound_s"):
        monkeypatch.setattr(controller, name, forbidden)
    read = (controller.design_controller(p), controller.l1_gain_force_to_position(p),
            controller.step_response_bound_s(p))
    for m in memos:
        m.cache_clear()
    for d in (got[0], read[0]):
        assert all(_same_array(getattr(d, n), getattr(direct[0], n)) for n in controller._DESIGN_ARRAYS)
        assert d.margins == direct[0].margins and d.report() == direct[0].report()
        assert (d.controller_rate_hz, d.integration_rate_hz) == (direct[0].controller_rate_hz,
                                                                 direct[0].integration_rate_hz)
    assert direct[0].poles.dtype.kind == "c"
    assert all(_bits(x) == _bits(y) for x, y in zip(direct[1:], read[1:], strict=True))
    assert all(_bits(x) == _bits(y) for x, y in zip(direct[1:], got[1:], strict=True))
    code = ("import sys; from ebca.model import controller; from ebca.model.spec import load_spec; "
            "from ebca.spec import SCENARIOS; "
            "p = load_spec(SCENARIOS / 'paper-3-quad.toml').follower_quadrotor; "
            "controller.design_controller(p); controller.l1_gain_force_to_position(p); "
            "controller.step_response_bound_s(p); print('control' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         check=True)
    assert out.stdout.strip() == "False"
