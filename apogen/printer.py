"""The C99 printer: SymPy expressions to C expressions, and the op counts of what it prints.

The printer carries all the mathematics of lowering (powers to multiplications, rationals to
literals, libm names per precision); the templates carry only file structure.
"""
from __future__ import annotations

from collections import Counter

import sympy as sp
from sympy.codegen.ast import float32, float64, real
from sympy.printing.c import C99CodePrinter

TRIG = (sp.sin, sp.cos, sp.tan, sp.asin, sp.acos, sp.atan, sp.atan2)
OP_KINDS = ("add", "mul", "div", "sqrt", "trig", "other")
MAX_UNROLLED_POW = 4


class ApoCPrinter(C99CodePrinter):
    """C99 printer for one precision, with a symbol-to-C-name map."""

    def __init__(self, precision: str = "double", names: dict[sp.Symbol, str] | None = None):
        if precision not in ("double", "float"):
            raise ValueError(precision)
        super().__init__({"type_aliases": {real: float32 if precision == "float" else float64}})
        self.precision = precision
        self.names = names or {}

    # -- literals ---------------------------------------------------------------------------
    def literal(self, value: float) -> str:
        """A C literal: shortest round-trip digits (9 significant for float), always with a point."""
        v = float(value)
        # below the smallest normal number of the type a literal is noise of the derivation
        # (e.g. 1e-50 where exact arithmetic gives 0); the compiler would flush it anyway
        if abs(v) < (1.1754943508222875e-38 if self.precision == "float" else 2.2250738585072014e-308):
            v = 0.0
        text = repr(v) if self.precision == "double" else f"{v:.9g}"
        mant, sep, exp = text.partition("e")
        if "." not in mant:
            mant += ".0"
        return mant + sep + exp + ("f" if self.precision == "float" else "")

    def _print_Integer(self, expr):
        return self.literal(float(expr))

    def _print_Rational(self, expr):
        return self.literal(float(expr))

    def _print_Float(self, expr):
        return self.literal(float(expr))

    def _print_NegativeOne(self, expr):
        return self.literal(-1.0)

    def _print_Half(self, expr):
        return self.literal(0.5)

    def _print_One(self, expr):
        return self.literal(1.0)

    def _print_Zero(self, expr):
        return self.literal(0.0)

    def _print_Pi(self, expr):
        return self.literal(float(sp.pi))

    # -- names ------------------------------------------------------------------------------
    def _print_Symbol(self, expr):
        return self.names.get(expr, expr.name)

    def _print_Piecewise(self, expr):
        """One-line nested conditionals; the last branch must be the catch-all (True)."""
        if expr.args[-1].cond != True:  # noqa: E712 (SymPy boolean)
            raise ValueError("a Piecewise needs a final (expr, True) branch to print as C")
        out = self._print(expr.args[-1].expr)
        for e, c in reversed(expr.args[:-1]):
            out = f"(({self._print(c)}) ? ({self._print(e)}) : ({out}))"
        return out

    # -- powers -----------------------------------------------------------------------------
    def _print_Pow(self, expr):
        base, exp = expr.args
        sqrt = "sqrtf" if self.precision == "float" else "sqrt"
        b = self.parenthesize(base, sp.printing.precedence.PRECEDENCE["Mul"] + 1)
        one = self.literal(1.0)
        if exp.is_Integer and 1 <= exp <= MAX_UNROLLED_POW:
            return "(" + "*".join([b] * int(exp)) + ")"
        if exp.is_Integer and -MAX_UNROLLED_POW <= exp <= -1:
            return f"({one}/(" + "*".join([b] * int(-exp)) + "))"
        if exp == sp.S.Half:
            return f"{sqrt}({self._print(base)})"
        if exp == -sp.S.Half:
            return f"({one}/{sqrt}({self._print(base)}))"
        if exp.is_Rational and exp.q == 2 and abs(exp.p) <= 2 * MAX_UNROLLED_POW:
            k = abs(int(exp.p)) // 2  # b^(k + 1/2) = b^k sqrt(b)
            prod = "*".join([b] * k + [f"{sqrt}({self._print(base)})"])
            return f"({prod})" if exp > 0 else f"({one}/({prod}))"
        fn = "powf" if self.precision == "float" else "pow"
        return f"{fn}({self._print(base)}, {self._print(exp)})"


def count_ops(expr: sp.Basic) -> Counter:
    """Operations by kind, counted on the expression tree as :class:`ApoCPrinter` lowers it."""
    c: Counter = Counter()

    def visit(e: sp.Basic) -> None:
        if e.is_Atom:
            return
        if isinstance(e, sp.Add):
            c["add"] += len(e.args) - 1
        elif isinstance(e, sp.Mul):
            num, den = [], []
            for f in e.args:
                if f.is_Pow and f.exp.is_Integer and f.exp < 0:
                    den.append(f)
                elif f.is_Rational and f.q != 1:
                    num.append(f)
                elif f == sp.S.NegativeOne:
                    c["add"] += 1  # negation
                else:
                    num.append(f)
            c["mul"] += max(len(num) - 1, 0)
            if den:
                c["div"] += 1
                c["mul"] += sum(int(-f.exp) for f in den) - 1
                for f in den:
                    visit(f.base)
                for f in num:
                    visit(f)
                return
        elif isinstance(e, sp.Pow):
            exp = e.exp
            if exp.is_Integer and 1 <= exp <= MAX_UNROLLED_POW:
                c["mul"] += int(exp) - 1
            elif exp.is_Integer and -MAX_UNROLLED_POW <= exp <= -1:
                c["div"] += 1
                c["mul"] += int(-exp) - 1
            elif exp == sp.S.Half:
                c["sqrt"] += 1
            elif exp == -sp.S.Half:
                c["sqrt"] += 1
                c["div"] += 1
            elif exp.is_Rational and exp.q == 2 and abs(exp.p) <= 2 * MAX_UNROLLED_POW:
                c["sqrt"] += 1
                c["mul"] += abs(int(exp.p)) // 2
                c["div"] += 1 if exp < 0 else 0
            else:
                c["other"] += 1
            visit(e.base)
            if not exp.is_Number:
                visit(exp)
            return
        elif isinstance(e, TRIG):
            c["trig"] += 1
        elif isinstance(e, (sp.Min, sp.Max)):
            c["other"] += len(e.args) - 1  # fmin / fmax
        elif isinstance(e, sp.Piecewise):
            c["other"] += len(e.args) - 1  # conditional selects
        elif isinstance(e, (sp.Function, sp.Abs)):
            c["other"] += 1
        elif isinstance(e, sp.Rel):
            c["other"] += 1
        elif isinstance(e, (sp.And, sp.Or, sp.Not)):
            c["other"] += len(e.args) - 1 if not isinstance(e, sp.Not) else 1
        for a in e.args:
            visit(a)

    visit(expr)
    return c
