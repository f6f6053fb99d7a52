"""sympy -> z3: the automaton's guards and resets as z3 terms, so the prover decides the
expressions the simulator executes (not a copy of them).

Operators covered: numbers (exact rationals), symbols, +, *, integer powers, Max, Min,
<, <=, >, >=, ==, !=, And, Or, Not, true/false. Anything else is an error naming the
operator, never a silent approximation.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any

import sympy as sp

__all__ = ["to_z3", "Z3ConversionError", "exact_real", "exact_fraction"]


class Z3ConversionError(ValueError):
    pass


def exact_fraction(x: float | int | Fraction | sp.Rational) -> Fraction:
    """The exact value of a binary float (or an integer, a fraction, a sympy rational) as a
    fraction: 0.7071067811865476 is the float's own value, not sqrt(2)/2, and subnormals,
    1e-300 and 1e300 are exact too. A non-finite number is an error (no z3 real is inf)."""
    if isinstance(x, sp.Rational):
        return Fraction(int(x.p), int(x.q))
    if isinstance(x, bool):
        raise Z3ConversionError(f"a boolean is not a number: {x!r}")
    if isinstance(x, float | int) and not isinstance(x, Fraction):
        if isinstance(x, float) and not math.isfinite(x):
            raise Z3ConversionError(f"no exact rational for the non-finite number {x!r}")
        return Fraction(x)
    if isinstance(x, Fraction):
        return x
    return exact_fraction(float(x))


def exact_real(x: float | int | Fraction | sp.Rational) -> Any:
    """A z3 rational equal to `x` exactly, written as p/q (z3 parses every such string; a
    decimal with an exponent such as '1e+300' it does not)."""
    f = exact_fraction(x)
    return _z3().RealVal(f"{f.numerator}/{f.denominator}")


def _z3():
    import z3

    return z3


def _max(z3, args):
    out = args[0]
    for a in args[1:]:
        out = z3.If(out >= a, out, a)
    return out


def _min(z3, args):
    out = args[0]
    for a in args[1:]:
        out = z3.If(out <= a, out, a)
    return out


def to_z3(expr: sp.Basic, env: dict[str, Any]) -> Any:
    """The z3 term of `expr`. `env` maps a symbol's name to a z3 term or a number; a symbol
    missing from env becomes a fresh z3 Real of that name and is added to env."""
    z3 = _z3()

    def conv(e: sp.Basic):
        if e is sp.true or e == sp.true:
            return z3.BoolVal(True)
        if e is sp.false or e == sp.false:
            return z3.BoolVal(False)
        if isinstance(e, sp.Symbol):
            if e.name not in env:
                env[e.name] = z3.Real(e.name)
            v = env[e.name]
            return exact_real(v) if isinstance(v, int | float | Fraction) else v
        if isinstance(e, sp.Rational):  # Integer too
            return z3.RealVal(f"{e.p}/{e.q}")
        if isinstance(e, sp.Float):
            return exact_real(sp.Rational(e))
        if isinstance(e, sp.Add):
            return z3.Sum([conv(a) for a in e.args])
        if isinstance(e, sp.Mul):
            out = conv(e.args[0])
            for a in e.args[1:]:
                out = out * conv(a)
            return out
        if isinstance(e, sp.Pow):
            base, ex = e.args
            if isinstance(ex, sp.Integer) and int(ex) >= 0:
                b = conv(base)
                out = z3.RealVal(1)
                for _ in range(int(ex)):
                    out = out * b
                return out
            if isinstance(ex, sp.Integer) and int(ex) < 0:
                b = conv(base)
                out = z3.RealVal(1)
                for _ in range(-int(ex)):
                    out = out * b
                return 1 / out
            raise Z3ConversionError(f"non-integer power {e}")
        if isinstance(e, sp.Max):
            return _max(z3, [conv(a) for a in e.args])
        if isinstance(e, sp.Min):
            return _min(z3, [conv(a) for a in e.args])
        rel = {sp.StrictLessThan: lambda a, b: a < b, sp.LessThan: lambda a, b: a <= b,
               sp.StrictGreaterThan: lambda a, b: a > b, sp.GreaterThan: lambda a, b: a >= b,
               sp.Equality: lambda a, b: a == b, sp.Unequality: lambda a, b: a != b}
        for cls, op in rel.items():
            if isinstance(e, cls):
                return op(conv(e.lhs), conv(e.rhs))
        if isinstance(e, sp.And):
            return z3.And(*[conv(a) for a in e.args])
        if isinstance(e, sp.Or):
            return z3.Or(*[conv(a) for a in e.args])
        if isinstance(e, sp.Not):
            return z3.Not(conv(e.args[0]))
        raise Z3ConversionError(f"no z3 form for {type(e).__name__}: {e}")

    return conv(sp.sympify(expr))
