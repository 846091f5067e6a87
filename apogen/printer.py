"""The C99 printer: SymPy expressions to C expressions, and the op counts of what it prints.

The printer carries all the mathematics of lowering (powers to multiplications, rationals to
literals, libm names per precision); the templates carry only file structure.

Every printed expression makes its operator precedence explicit (MISRA C:2012 rule 12.1): the
text SymPy's printer gives is parsed as C and written back with parentheses around each operand
of a binary or conditional operator that is itself a binary operator of another precedence, or a
negation, e.g. ``(a*b) + c`` and ``(-a)*b``. Only parentheses are added: the parse is C's own, so
the evaluation order, and so every rounding, stays what it was.
"""
from __future__ import annotations

import re
from collections import Counter

import sympy as sp
from sympy.codegen.ast import float32, float64, real
from sympy.printing.c import C99CodePrinter
from sympy.printing.precedence import precedence

TRIG = (sp.sin, sp.cos, sp.tan, sp.asin, sp.acos, sp.atan, sp.atan2)
OP_KINDS = ("add", "mul", "div", "sqrt", "trig", "other")
MAX_UNROLLED_POW = 4
#: sums of this many terms or more print as a balanced tree (ApoCPrinter._print_Add): the long
#: sums of the guidance steps; the six-term rows of an STM stay as written, alike from one
#: output to the next, so that the compiler computes two at a time (saa_stm: 952 instructions
#: per call at 8, 1035 at 4)
BALANCED_SUM = 8


class ApoCPrinter(C99CodePrinter):
    """C99 printer for one precision, with a symbol-to-C-name map."""

    def __init__(self, precision: str = "double", names: dict[sp.Symbol, str] | None = None,
                 explicit_precedence: bool = True):
        if precision not in ("double", "float"):
            raise ValueError(precision)
        super().__init__({"type_aliases": {real: float32 if precision == "float" else float64}})
        self.precision = precision
        self.names = names or {}
        self.explicit_precedence = explicit_precedence

    def doprint(self, expr, assign_to=None):
        """The C text of ``expr``, its precedence made explicit (unless ``explicit_precedence``
        is off: then SymPy's text as it is)."""
        text = super().doprint(expr, assign_to)
        if not self.explicit_precedence or assign_to is not None or not isinstance(text, str) or "\n" in text:
            return text
        return explicit_precedence(text)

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

    # -- sums -------------------------------------------------------------------------------
    def _print_Add(self, expr, order=None):
        """A sum of BALANCED_SUM terms or more as a balanced tree, ((a + b) + (c - d)) + ...:
        the additions of a long sum (a gradient over the obstacles, a rate) are a chain of
        dependent operations when written left to right, log2 deep this way; pairwise
        summation also rounds no worse."""
        terms = self._as_ordered_terms(expr, order=order)
        coeffs = [t.as_coeff_Mul() for t in terms]
        c0 = abs(coeffs[0][0])
        if c0 != 1 and all(abs(c) == c0 for c, _ in coeffs):
            # c a + c b as c (a + b): SymPy distributes a number over a sum, the C need not
            neg = all(c < 0 for c, _ in coeffs)
            inner = sp.Add(*[r if (c > 0) != neg else -r for c, r in coeffs], evaluate=False)
            return f"{self.literal(float(-c0 if neg else c0))}*({self._print(inner)})"
        if len(terms) < BALANCED_SUM:
            return super()._print_Add(expr, order)
        prec = precedence(expr)
        parts = []
        for term in terms:
            t = self._print(term)
            sign = 1
            if t.startswith("-") and not term.is_Add:
                sign, t = -1, t[1:]
            if precedence(term) < prec or term.is_Add:
                t = f"({t})"
            parts.append((sign, t))
        while len(parts) > 1:
            paired = []
            for (s1, a), (s2, b) in zip(parts[0::2], parts[1::2]):
                if s1 > 0:
                    paired.append((1, f"({a} {'+' if s2 > 0 else '-'} {b})"))
                elif s2 > 0:
                    paired.append((1, f"({b} - {a})"))
                else:
                    paired.append((-1, f"({a} + {b})"))
            if len(parts) % 2:
                paired.append(parts[-1])
            parts = paired
        sign, text = parts[0]
        return text[1:-1] if sign > 0 else f"-{text}"

    # -- saturations -------------------------------------------------------------------------
    def _print_Max(self, expr):
        return self._bound(expr, "max") or super()._print_Max(expr)

    def _print_Min(self, expr):
        return self._bound(expr, "min") or super()._print_Min(expr)

    def _bound(self, expr, kind: str) -> str | None:
        """max or min against a constant (a saturation, a clip, a floor) as a conditional,
        ``(x > c) ? x : c``, which the compiler makes one instruction where libm's fmax and
        fmin are calls. Constant last: for a NaN x the conditional gives c, as fmax(x, c)
        does, so the value is libm's for every input. Without a constant argument the libm
        function is printed (two NaN-able operands keep its semantics). The emitter names a
        compound x first (apogen.emit), so that it is not written twice."""
        consts = [a for a in expr.args if a.is_Number]
        if not consts:
            return None
        rest = [a for a in expr.args if not a.is_Number]
        if not rest:
            return self._print(expr.func(*consts))
        out = self._print(rest[0] if len(rest) == 1 else expr.func(*rest, evaluate=False))
        if not (len(rest) == 1 and (rest[0].is_Atom or isinstance(rest[0], (sp.Min, sp.Max)))):
            out = f"({out})"
        op = ">" if kind == "max" else "<"
        for c in consts:
            lit = self._print(c)
            out = f"(({out} {op} {lit}) ? {out} : {lit})"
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



# -- MISRA C:2012 rule 12.1: the precedence of operators made explicit --------------------------
#
# "An expression whose precedence is in the range 2 to 12 should have parentheses around any
# operand that has both a precedence of less than 13 and a precedence greater than the precedence
# of the expression" (binary operators 3 to 12, ?: 2; unary operators 13). Negations are
# parenthesised as operands too ((-a)*b), which the rule allows and which reads the same as it
# evaluates.

BINARY_PRECEDENCE = {"*": 12, "/": 12, "%": 12, "+": 11, "-": 11, "<<": 10, ">>": 10,
                     "<": 9, ">": 9, "<=": 9, ">=": 9, "==": 8, "!=": 8, "&": 7, "^": 6, "|": 5,
                     "&&": 4, "||": 3}
_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?[fFlLuU]*)"
                    r"|(?P<name>[A-Za-z_]\w*)"
                    r"|(?P<op>->|<<|>>|<=|>=|==|!=|&&|\|\||[-+*/%<>!~&|^?:()\[\],.]))")
_CASTS = {"double", "float", "int", "long", "unsigned"}


class _Expr:
    """A parsed C expression: kind 'atom' (text), 'paren' (a), 'unary' (op, a), 'binary'
    (op, a, b), 'cond' (a, b, c), 'call' (name, args), 'cast' (type, a); ``spaced``: the
    operator was written with spaces around it."""

    __slots__ = ("kind", "op", "args", "spaced")

    def __init__(self, kind, op=None, args=(), spaced=False):
        self.kind, self.op, self.args, self.spaced = kind, op, tuple(args), spaced

    def precedence(self) -> int:
        if self.kind == "binary":
            return BINARY_PRECEDENCE[self.op]
        if self.kind == "cond":
            return 2
        if self.kind in ("unary", "cast"):
            return 13
        return 16

    def spine(self) -> tuple[list["_Expr"], list["_Expr"]]:
        """A chain of binary operators of one precedence, ((a op b) op c) ...: its operands and its
        operator nodes, left to right (walked without recursion: sums of hundreds of terms)."""
        ops, e = [], self
        while e.kind == "binary" and e.args[0].kind == "binary" and e.args[0].precedence() == e.precedence():
            ops.append(e)
            e = e.args[0]
        ops.append(e)
        ops.reverse()
        return [ops[0].args[0]] + [o.args[1] for o in ops], ops

    def key(self):
        """The tree without its parentheses (what the compiler evaluates)."""
        if self.kind == "paren":
            return self.args[0].key()
        if self.kind == "binary":
            operands, ops = self.spine()
            return ("binary", tuple(o.op for o in ops), tuple(a.key() for a in operands))
        return (self.kind, self.op, tuple(a.key() if isinstance(a, _Expr) else a for a in self.args))


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.toks: list[tuple[str, str, bool]] = []  # (kind, text, preceded by a space)
        pos = 0
        while pos < len(text):
            m = _TOKEN.match(text, pos)
            if m is None or m.end() == pos:
                if text[pos:].strip() == "":
                    break
                raise ValueError(f"cannot parse C expression at {text[pos:pos + 40]!r}: {text[:200]!r}")
            kind = m.lastgroup
            self.toks.append((kind, m.group(kind), m.start(kind) > pos))
            pos = m.end()
        self.i = 0

    def peek(self, k: int = 0) -> str | None:
        j = self.i + k
        return self.toks[j][1] if j < len(self.toks) else None

    def take(self, expected: str | None = None) -> tuple[str, str, bool]:
        if self.i >= len(self.toks) or (expected is not None and self.toks[self.i][1] != expected):
            got = self.peek()
            raise ValueError(f"C expression: expected {expected or 'more'}, got {got!r} in {self.text[:200]!r}")
        tok = self.toks[self.i]
        self.i += 1
        return tok

    def parse(self) -> _Expr:
        e = self.expression()
        if self.i != len(self.toks):
            raise ValueError(f"C expression: unexpected {self.peek()!r} in {self.text[:200]!r}")
        return e

    def expression(self) -> _Expr:
        cond = self.binary(3)
        if self.peek() != "?":
            return cond
        spaced = self.take("?")[2]
        a = self.expression()
        self.take(":")
        return _Expr("cond", None, (cond, a, self.expression()), spaced)

    def binary(self, min_prec: int) -> _Expr:
        lhs = self.unary()
        while True:
            tok = self.i < len(self.toks) and self.toks[self.i]
            p = BINARY_PRECEDENCE.get(tok[1]) if tok and tok[0] == "op" else None
            if p is None or p < min_prec:
                return lhs
            self.i += 1
            rhs = self.binary(p + 1)  # left-associative
            lhs = _Expr("binary", tok[1], (lhs, rhs), tok[2])

    def unary(self) -> _Expr:
        t = self.peek()
        if t in ("-", "+", "!", "~"):
            self.take()
            return _Expr("unary", t, (self.unary(),))
        if t == "(" and self.peek(1) in _CASTS and self.peek(2) == ")":
            self.take()
            typ = self.take()[1]
            self.take(")")
            return _Expr("cast", typ, (self.unary(),))
        return self.postfix()

    def postfix(self) -> _Expr:
        kind, t, _ = self.take()
        if t == "(":
            e = _Expr("paren", None, (self.expression(),))
            self.take(")")
        elif kind in ("num", "name"):
            e = _Expr("atom", t)
            if kind == "name" and self.peek() == "(":
                self.take("(")
                args = []
                if self.peek() != ")":
                    args.append(self.expression())
                    while self.peek() == ",":
                        self.take(",")
                        args.append(self.expression())
                self.take(")")
                e = _Expr("call", t, args)
        else:
            raise ValueError(f"C expression: unexpected {t!r} in {self.text[:200]!r}")
        while self.peek() in ("[", "->", "."):
            op = self.take()[1]
            if op == "[":
                idx = self.expression()
                self.take("]")
                e = _Expr("index", None, (e, idx))
            else:
                e = _Expr("member", op, (e, self.take()[1]))
        return e


def _operand(e: _Expr, prec: int) -> str:
    text = _write(e)
    q = e.precedence()
    if (e.kind in ("binary", "cond") and q != prec) or (e.kind == "unary" and e.op == "-"):
        return f"({text})"
    return text


def _write(e: _Expr) -> str:
    k = e.kind
    if k == "atom":
        return e.op
    if k == "paren":
        return f"({_write(e.args[0])})"
    if k == "call":
        return f"{e.op}({', '.join(_write(a) for a in e.args)})"
    if k == "index":
        return f"{_write(e.args[0])}[{_write(e.args[1])}]"
    if k == "member":
        return f"{_write(e.args[0])}{e.op}{e.args[1]}"
    if k == "unary":
        a = e.args[0]
        text = _write(a)
        return f"{e.op}({text})" if a.kind in ("unary", "cast", "binary", "cond") else e.op + text
    if k == "cast":
        return f"({e.op}) {_write(e.args[0])}"
    if k == "binary":
        p = e.precedence()
        operands, ops = e.spine()
        parts = [_operand(operands[0], p)]
        for o, a in zip(ops, operands[1:]):
            parts.append(f" {o.op} " if o.spaced else o.op)
            parts.append(_operand(a, p))
        return "".join(parts)
    a, b, c = e.args
    return f"{_operand(a, 2)} ? {_operand(b, 2)} : {_operand(c, 2)}"


def parse_c(text: str) -> _Expr:
    """The parse of a C expression (as the compiler groups it)."""
    return _Parser(text).parse()


def explicit_precedence(text: str) -> str:
    """``text`` (a C expression) with the precedence of its operators made explicit (MISRA C:2012
    rule 12.1): only parentheses are added."""
    return _write(parse_c(text))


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
