"""The C printer and its op counts."""
import sympy as sp

from apogen.printer import ApoCPrinter, count_ops

x, y = sp.symbols("x y", real=True)


def test_literals_per_precision():
    d, f = ApoCPrinter("double"), ApoCPrinter("float")
    assert [d.literal(v) for v in (1, 0.1, 1e-9, -2.5)] == ["1.0", "0.1", "1.0e-09", "-2.5"]
    assert [f.literal(v) for v in (1, 0.1, 1 / 3)] == ["1.0f", "0.1f", "0.333333333f"]
    assert float(d.literal(1 / 3)) == 1 / 3  # round-trip digits


def test_powers_are_lowered():
    d, f = ApoCPrinter("double"), ApoCPrinter("float")
    assert d.doprint(x**2) == "(x*x)"
    assert d.doprint(x**-2) == "(1.0/(x*x))"
    assert d.doprint(sp.sqrt(x)) == "sqrt(x)"
    assert d.doprint(x ** sp.Rational(3, 2)) == "(x*sqrt(x))"
    assert f.doprint(x**-sp.Rational(3, 2)) == "(1.0f/(x*sqrtf(x)))"
    assert f.doprint(x**7) == "powf(x, 7.0f)"
    assert f.doprint(sp.sin(x) + sp.atan2(x, y)) == "sinf(x) + atan2f(x, y)"


def test_names_map_symbols_to_array_elements():
    p = ApoCPrinter("double", {x: "r0[1]"})
    assert p.doprint(2 * x) == "2.0*r0[1]"


def test_op_counts_by_kind():
    c = count_ops(sp.sin(x) / y**2 + 3 * x * y - sp.sqrt(y) + x ** sp.Rational(3, 2))
    assert c["trig"] == 1 and c["sqrt"] == 2 and c["div"] == 1
    assert c["add"] == 3 + 1 - 1 or c["add"] == 4  # three additions, one of them a subtraction
    assert c["mul"] >= 3



def test_long_sums_print_as_balanced_trees():
    a, b, c, d, e, f, g, h, i = sp.symbols("a b c d e f g h i", real=True)
    p = ApoCPrinter("double")
    # short sums as SymPy writes them: an STM's rows of six terms stay alike, which lets the
    # compiler compute two at a time
    assert p.doprint(a + b + c + d) == "a + b + c + d"
    assert p.doprint(a + b + c + d + e + f + g + h) == "((a + b) + (c + d)) + ((e + f) + (g + h))"
    assert p.doprint(a - b - c - d + e + f + g + h + i) == "(((a - b) - (c + d)) + ((e + f) + (g + h))) + i"
    assert p.doprint(-a - b - c - d - e - f - g - h) == "-(((a + b) + (c + d)) + ((e + f) + (g + h)))"


def test_a_common_number_is_factored_out_of_a_sum():
    p = ApoCPrinter("double")
    assert p.doprint(x / 2 + y / 2) == "0.5*(x + y)"
    assert p.doprint(-x / 2 - y / 2) == "(-0.5)*(x + y)"
    assert p.doprint(sp.Float(0.0002) * x - sp.Float(0.0002) * y) == "0.0002*(x - y)"
    assert p.doprint(2 * x + 3 * y) == "(2.0*x) + (3.0*y)"


def test_saturations_print_as_conditionals_with_libms_nan_semantics():
    p, f = ApoCPrinter("double"), ApoCPrinter("float")
    assert p.doprint(sp.Max(x, 1)) == "((x > 1.0) ? x : 1.0)"
    assert f.doprint(sp.Min(x, 2)) == "((x < 2.0f) ? x : 2.0f)"
    # a clip: the constant last, so a NaN operand gives the bound, as fmax/fmin do
    assert p.doprint(sp.Max(sp.Min(x, 20), -20)) == \
        "((((x < 20.0) ? x : 20.0) > (-20.0)) ? ((x < 20.0) ? x : 20.0) : (-20.0))"
    assert p.doprint(sp.Max(x, y)) == "fmax(x, y)"  # two operands that can be NaN: libm


# -- MISRA C:2012 rule 12.1: precedence made explicit, values unchanged -----------------------

import ctypes  # noqa: E402
import functools  # noqa: E402
import random  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from apogen.printer import BINARY_PRECEDENCE, explicit_precedence, parse_c  # noqa: E402

z = sp.Symbol("z", real=True)
SYMS = (x, y, z)


def test_operands_of_another_precedence_are_parenthesised():
    d = ApoCPrinter("double")
    assert d.doprint(x * y + z) == "(x*y) + z"
    assert d.doprint(x - y * z) == "x - (y*z)"
    assert d.doprint(-x * y + z) == "((-x)*y) + z"
    assert d.doprint(-x - y) == "(-x) - y"
    assert d.doprint(-x / y) == "(-x)/y"
    assert d.doprint(sp.Or(sp.And(x < y, y < z), x > 1)) == "((x < y) && (y < z)) || (x > 1.0)"
    assert d.doprint(sp.Piecewise((x * y, x < y), (z, True))) == "((x < y) ? (x*y) : (z))"
    # one precedence: left to right as C reads it, nothing to add
    assert d.doprint(x + y - z) == "x + y - z"
    assert d.doprint(x * y / z) == "x*y/z"
    assert ApoCPrinter("double", explicit_precedence=False).doprint(x * y + z) == "x*y + z"


def test_explicit_precedence_on_c_text():
    assert explicit_precedence("a - b - c*d + e/f/g") == "a - b - (c*d) + (e/f/g)"
    assert explicit_precedence("-a*b[2] + s->k[1]*f(x*y + 1.0, -z)") == "((-a)*b[2]) + (s->k[1]*f((x*y) + 1.0, -z))"
    assert explicit_precedence("a < b ? c*d : -e") == "(a < b) ? (c*d) : (-e)"
    assert explicit_precedence("!(a && b || c)") == "!((a && b) || c)"
    assert explicit_precedence("(((x) > 0) - ((x) < 0))") == "(((x) > 0) - ((x) < 0))"
    with pytest.raises(ValueError):
        explicit_precedence("a + ")


def _random_expr(rnd: random.Random, depth: int) -> sp.Expr:
    """A random real expression over x, y, z of the kinds the kernels print."""
    if depth == 0 or rnd.random() < 0.15:
        leaf = rnd.choice(["sym", "sym", "sym", "int", "rat", "float"])
        if leaf == "sym":
            return rnd.choice(SYMS)
        if leaf == "int":
            return sp.Integer(rnd.randint(-5, 5))
        if leaf == "rat":
            return sp.Rational(rnd.randint(-9, 9), rnd.randint(2, 7))
        return sp.Float(rnd.uniform(-10, 10))
    sub = lambda: _random_expr(rnd, depth - 1)  # noqa: E731
    kind = rnd.choice(["add", "add", "mul", "mul", "neg", "pow", "div", "fn", "minmax", "piecewise"])
    if kind == "add":
        return sp.Add(*[sub() for _ in range(rnd.randint(2, 4))])
    if kind == "mul":
        return sp.Mul(*[sub() for _ in range(rnd.randint(2, 3))])
    if kind == "neg":
        return -sub()
    if kind == "div":
        return sub() / sub()
    if kind == "pow":
        e = rnd.choice([2, 3, 4, -1, -2, -3, sp.S.Half, -sp.S.Half, sp.Rational(3, 2), sp.Rational(-5, 2), 5])
        return sp.Pow(sub(), e)
    if kind == "fn":
        f = rnd.choice([sp.sin, sp.cos, sp.atan, sp.Abs, sp.exp])
        return f(sub()) if f is not sp.exp else sp.exp(sp.sin(sub()))
    if kind == "minmax":
        return rnd.choice([sp.Min, sp.Max])(sub(), sub())
    a, b, c, d = sub(), sub(), sub(), sub()
    cond = rnd.choice([a < b, sp.And(a < b, c > d), sp.Or(a >= b, c <= d), sp.Not(a < b)])
    return sp.Piecewise((c, cond), (d, True))


@functools.lru_cache(maxsize=None)
def _cases(n: int = 150, seed: int = 12) -> tuple:
    rnd = random.Random(seed)
    out = []
    while len(out) < n:
        try:
            e = _random_expr(rnd, 3)
        except (TypeError, ValueError):  # e.g. Min of a complex infinity from a division by 0
            continue
        if e.free_symbols and not e.has(sp.zoo, sp.nan, sp.oo, -sp.oo, sp.I):
            out.append(e)
    return tuple(out)


def _tokens(text: str) -> list[str]:
    from apogen.printer import _Parser

    return [t for _, t, _ in _Parser(text).toks if t not in "()"]


@pytest.mark.parametrize("precision", ["double", "float"])
def test_explicit_precedence_keeps_the_parse_and_the_operations(precision):
    """On random expressions the text with explicit precedence parses (as C groups it) to the
    same tree as SymPy's, with the same operators and operands in the same order: only
    parentheses were added; and what MISRA rule 12.1 asks is met."""
    new, old = ApoCPrinter(precision), ApoCPrinter(precision, explicit_precedence=False)
    for e in _cases(150):
        a, b = old.doprint(e), new.doprint(e)
        assert parse_c(a).key() == parse_c(b).key(), (a, b)
        assert _tokens(a) == _tokens(b)
        assert count_ops(e) == count_ops(sp.sympify(e))
        _assert_misra_12_1(parse_c(b), b)


def _assert_misra_12_1(e, text):
    """Every operand of an operator of precedence 2 to 12 with a precedence below 13 and above
    the operator's (and every negation) is in parentheses."""
    stack = [e]
    while stack:
        node = stack.pop()
        if node.kind in ("binary", "cond"):
            p = node.precedence()
            for a in node.args:
                if a.kind in ("binary", "cond") and a.precedence() != p:
                    raise AssertionError(f"{a.op} inside {node.op or '?:'} without parentheses: {text}")
                if a.kind == "unary" and a.op == "-":
                    raise AssertionError(f"negation inside {node.op or '?:'} without parentheses: {text}")
        stack.extend(a for a in node.args if hasattr(a, "kind"))


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_explicit_precedence_keeps_the_values(tmp_path):
    """The C of random expressions, as SymPy prints it and with the parentheses added, compiled
    side by side: bit-identical results at random points (NaN where both give NaN), and both
    the expression NumPy evaluates."""
    cases = _cases(150)
    new, old = ApoCPrinter("double"), ApoCPrinter("double", explicit_precedence=False)
    src = ["#include <math.h>", "#include <stdbool.h>"]
    for i, e in enumerate(cases):
        for tag, pr in (("old", old), ("new", new)):
            src.append(f"double {tag}{i}(double x, double y, double z) {{ return {pr.doprint(e)}; }}")
    (tmp_path / "e.c").write_text("\n".join(src) + "\n")
    so = tmp_path / "e.so"
    subprocess.run(["gcc", "-std=c99", "-O1", "-ffp-contract=off", "-fPIC", "-shared", "-w",
                    str(tmp_path / "e.c"), "-o", str(so), "-lm"], check=True, capture_output=True)
    lib = ctypes.CDLL(str(so))
    pts = np.random.default_rng(5).uniform(-3, 3, size=(40, 3))
    agree = compared = 0
    for i, e in enumerate(cases):
        fo, fn = getattr(lib, f"old{i}"), getattr(lib, f"new{i}")
        for f in (fo, fn):
            f.restype, f.argtypes = ctypes.c_double, [ctypes.c_double] * 3
        ref = sp.lambdify(SYMS, e, modules="math")
        for p in pts:
            vo, vn = fo(*p), fn(*p)
            assert np.float64(vo).tobytes() == np.float64(vn).tobytes() or (np.isnan(vo) and np.isnan(vn)), \
                (new.doprint(e), p, vo, vn)
            try:
                vp = float(ref(*map(float, p)))
            except (ValueError, ZeroDivisionError, OverflowError, TypeError):  # math's domain errors
                continue
            if np.isfinite(vp) and np.isfinite(vn) and abs(vp) < 1e12:
                compared += 1
                agree += bool(np.isclose(vn, vp, rtol=1e-7, atol=1e-9 * max(1.0, abs(vp))))
    assert compared > 0.5 * len(cases) * len(pts)
    assert agree == compared, (agree, compared)


def test_binary_precedences_are_cs():
    # the table the parser and rule 12.1 use: C's grouping, lowest first
    order = ["||", "&&", "|", "^", "&", "==", "<", "<<", "+", "*"]
    assert [BINARY_PRECEDENCE[o] for o in order] == sorted(BINARY_PRECEDENCE[o] for o in order)


# -- the lowering: values shared across steps, one finiteness test ------------------------------
def _tiny_kernel():
    from apogen.derive.ir import Arg, Kernel, let

    a, o = Arg("a", (3,), "m", "a vector"), Arg("o", (20,), "m", "a long array")
    out = Arg("y", (2,), "m", "outputs", "output")
    A, O = a.matrix(), o.matrix()
    u, w, z = (sp.Symbol(n, real=True) for n in ("u", "w", "z"))
    steps = [let([(u, sp.sqrt(A[0] ** 2 + A[1] ** 2))], "first"),
             let([(w, sp.sqrt(A[0] ** 2 + A[1] ** 2)), (z, A[2] - O[0] + A[0] - O[1])], "second: w is u")]
    return Kernel(name="tiny", family="t", summary="t", inputs=[a, o], outputs=[out], steps=steps,
                  results={"y": sp.Matrix([u + w + z, sp.Max(z, 1)])}, equations=())


def test_lowering_shares_equal_steps_and_tests_finiteness_once():
    from apogen.emit import lower

    body = "\n".join(lower(_tiny_kernel(), "double").body)
    assert body.count("sqrt(") == 1  # w is u: computed once
    assert "const double w" not in body
    assert body.count("isfinite(") == 3  # the inputs' sum (twice: the test and the status) and the outputs'
    assert "for (fin_k = 0; fin_k < 20; fin_k += 4) {" in body  # the long array in a loop
    assert "fmax" not in body and "? z : 1.0" in body  # a saturation as a conditional
