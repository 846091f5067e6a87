"""Lowering of kernels to C and writing of the generated tree.

kernel (derive.ir) -> dead-code elimination -> CSE per step -> printed C lines + op counts
-> Jinja2 templates (file structure only) -> a temporary folder -> renamed into place.
"""
from __future__ import annotations

import dataclasses
import json
from collections import Counter
from dataclasses import dataclass

import jinja2
import sympy as sp

from apogen import __version__, output, plan_c
from apogen.config import Config
from apogen.paths import templates_dir
from apogen.printer import OP_KINDS, ApoCPrinter, count_ops
from apogen.derive.ir import STATUS, Arg, Guard, Kernel, Let, Plan, Solve
from apogen.derive.linalg import elimination_steps

PREFIX = "apo_"
#: partial sums of the finiteness test of the inputs (a multiple of the vector width)
FIN_LANES = 4


@dataclass
class CFunction:
    """One lowered function, as plain data (JSON-able: the derivation cache stores it).

    Everything the templates and the manifest need is here; the SymPy kernel is not kept."""

    name: str
    family: str
    summary: str
    signature: str
    body: list[str]
    ops: dict[str, int]
    statuses: list[str]
    #: static C helpers this body calls, name -> C text
    helpers: dict[str, str]
    #: argument descriptions (name, shape, size, units, doc, role)
    inputs: list[dict]
    outputs: list[dict]
    equations: list[str]
    notes: list[str]
    #: the state struct (type_name, c_type, doc, reads, c_declaration, members), or None
    state: dict | None
    #: this function's entry of manifest.json
    manifest: dict
    #: golden vectors of the self-test (apogen.goldens.vectors), computed next to the lowering
    goldens: list[dict] = dataclasses.field(default_factory=list)

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> "CFunction":
        return cls(**d)


def _ctype(precision: str) -> str:
    return "double" if precision == "double" else "float"


def c_state_type(kernel: Kernel) -> str:
    return f"{PREFIX}{kernel.state.type_name}"


def c_struct(state, precision: str) -> str:
    """The typedef of a state struct; every member comment gives its units."""
    real = _ctype(precision)
    lines = [f"/* {state.doc} */", "typedef struct {"]
    for m in state.members:
        dim = f"[{m.size}]" if m.shape else ""
        lines.append(f"    {real} {m.name}{dim}; /* [{m.units}] {m.doc} */")
    lines.append(f"}} {PREFIX}{state.type_name};")
    return "\n".join(lines)


def c_signature(kernel: Kernel, precision: str) -> str:
    real = _ctype(precision)
    parts = []
    if kernel.state is not None:
        parts.append(f"{c_state_type(kernel)} *state")
    for a in kernel.inputs:
        parts.append(f"{real} {a.name}" if not a.shape else f"const {real} {a.name}[{a.size}]")
    for a in kernel.outputs:
        parts.append(f"{real} {a.name}[{a.size}]")
    return f"int {PREFIX}{kernel.name}({', '.join(parts)})"


def _live_steps(kernel: Kernel) -> list:
    """Drop Let entries nothing downstream uses (keeps the C free of unused variables)."""
    needed: set[sp.Symbol] = set()
    for m in list(kernel.results.values()) + list(kernel.state_results.values()):
        for e in m:
            needed |= e.free_symbols
    out = []
    for step in reversed(kernel.steps):
        if isinstance(step, Guard):
            needed |= step.condition.free_symbols
            out.append(step)
            continue
        if isinstance(step, Solve):
            if needed & set(step.x):
                for e in list(step.a) + list(step.b):
                    needed |= sp.sympify(e).free_symbols
                out.append(step)
            continue
        if isinstance(step, Plan):
            if needed & set(step.x):
                for _, es in step.operands():
                    for e in es:
                        needed |= sp.sympify(e).free_symbols
                out.append(step)
            continue
        keep = []
        for s, e in reversed(list(zip(step.symbols, step.exprs))):
            if s in needed:
                keep.insert(0, (s, e))
                needed |= e.free_symbols
        if keep:
            out.append(Let(tuple(s for s, _ in keep), tuple(e for _, e in keep), step.doc))
    return list(reversed(out))


def _input_guards(kernel: Kernel, steps: list) -> tuple[list[Guard], list]:
    """The leading guards that read only inputs (checked with the envelope, before any work)."""
    inputs: set[sp.Symbol] = set()
    for a in kernel.inputs:
        inputs |= set(a.symbols())
    lead = []
    for i, step in enumerate(steps):
        if not (isinstance(step, Guard) and step.condition.free_symbols <= inputs):
            return lead, steps[i:]
        lead.append(step)
    return lead, []


def _name_bound_operands(repl: list, reduced: list, temps) -> tuple[list, list]:
    """The CSE's (temporaries, reduced expressions) with every non-atomic operand of a Min or a
    Max against a constant named by a new temporary (appended to the temporaries)."""
    extra: list = []

    def name(e):
        if e.is_Atom:
            return e
        args = [name(a) for a in e.args]
        if isinstance(e, (sp.Min, sp.Max)) and any(a.is_Number for a in args):
            out = []
            for a in args:
                if not a.is_Atom:
                    t = next(temps)
                    extra.append((t, a))
                    a = t
                out.append(a)
            return e.func(*out)
        return e.func(*args) if any(x is not y for x, y in zip(args, e.args)) else e

    new_repl = [(t, name(e)) for t, e in repl]
    new_reduced = [name(e) for e in reduced]
    return new_repl + extra, new_reduced


def share_lets(steps: list) -> tuple[list, dict]:
    """Value numbering over the named steps: an entry whose expression (after the renames so far)
    is a symbol, a number or the expression of an earlier entry is dropped and renamed to it in
    everything after. Returns the steps and the renames (for the results).

    Every earlier entry is in scope of every later statement (each guard nests what follows it),
    so a rename never reaches out of a branch."""
    alias: dict[sp.Symbol, sp.Expr] = {}
    seen: dict[sp.Expr, sp.Symbol] = {}
    out = []
    for step in steps:
        if isinstance(step, Guard):
            out.append(dataclasses.replace(step, condition=step.condition.xreplace(alias)) if alias else step)
            continue
        if isinstance(step, Solve):
            out.append(dataclasses.replace(step, a=step.a.xreplace(alias), b=step.b.xreplace(alias)) if alias else step)
            continue
        if isinstance(step, Plan):
            out.append(step.replace_operands(lambda e: e.xreplace(alias)) if alias else step)
            continue
        keep = []
        for s, e in zip(step.symbols, step.exprs):
            e = e.xreplace(alias) if alias else e
            if e.is_Symbol or e.is_Number:
                alias[s] = e
            elif e in seen:
                alias[s] = seen[e]
            else:
                seen[e] = s
                keep.append((s, e))
        if keep:
            out.append(Let(tuple(s for s, _ in keep), tuple(e for _, e in keep), step.doc))
    return out, alias


def _uses(e: sp.Expr, names: set, tdef: dict) -> bool:
    """Whether ``e`` reads one of ``names``, directly or through the temporaries ``tdef`` defines."""
    seen: set = set()
    stack = [e]
    while stack:
        for s in stack.pop().free_symbols:
            if s in names:
                return True
            if s in tdef and s not in seen:
                seen.add(s)
                stack.append(tdef[s])
    return False


def lower(kernel: Kernel, precision: str) -> CFunction:
    """The C body of one kernel, with op counts of everything it evaluates.

    The body has one exit. One test of the inputs against their envelope (which NaN and inf
    fail) comes first; only when it fails is the status told apart (NONFINITE, then each input
    guard's own status, then DOMAIN). Each later guard nests the rest of the work in its else
    branch. On any failure the outputs are zeroed once, before the single return.
    """
    real = _ctype(precision)
    names: dict[sp.Symbol, str] = {}
    for a in kernel.inputs:
        for i, s in enumerate(a.symbols()):
            names[s] = a.name if not a.shape else f"{a.name}[{i}]"
    members = list(kernel.state.members) if kernel.state is not None else []
    if kernel.state_reads:
        for m in members:
            for i, s in enumerate(m.symbols()):
                names[s] = f"state->{m.name}" if not m.shape else f"state->{m.name}[{i}]"
    pr = ApoCPrinter(precision, names)
    ops: Counter = Counter()
    temps = sp.numbered_symbols("tmp", real=True)
    body: list[str] = []
    statuses = ["OK"]
    depth = [0]

    def line(text: str) -> None:
        body.append("    " * depth[0] + text)

    def add_status(status: str) -> None:
        if status not in statuses:
            statuses.append(status)

    def fail_branch(condition: str, status: str) -> None:
        """``if (!(condition)) { status = X; } else {`` -- the caller's work goes inside."""
        line(f"if (!({condition})) {{")
        line(f"    status = APO_{status};")
        line("} else {")
        depth[0] += 1
        add_status(status)

    fabs = "fabsf" if precision == "float" else "fabs"
    read = [dataclasses.replace(m, name=f"state->{m.name}") for m in members] if kernel.state_reads else []
    lead, steps = _input_guards(kernel, _live_steps(kernel))
    # a solve certified in the natural pivot order is written out as straight-line elimination
    steps = [x for st in steps for x in (elimination_steps(st) if isinstance(st, Solve) and st.unrolled else [st])]
    hot, finite, free, looped = [], [], [], []
    for a in read + list(kernel.inputs):
        elems = [a.name] if not a.shape else [f"{a.name}[{i}]" for i in range(a.size)]
        if a.bound is None and a.size >= 4 * FIN_LANES:
            looped.append((a.name, a.size))
            continue
        for x in elems:
            if a.bound is None:
                free.append(x)
                continue
            finite.append(f"isfinite({x})")
            if a.bound[0] == -a.bound[1]:
                hot.append(f"({fabs}({x}) <= {pr.literal(a.bound[1])})")
            else:
                hot.append(f"({x} >= {pr.literal(a.bound[0])}) && ({x} <= {pr.literal(a.bound[1])})")
            ops["other"] += 1 if a.bound[0] == -a.bound[1] else 2
    guard_c = []
    for g in lead:
        ops.update(count_ops(g.condition))
        guard_c.append((f"({pr.doprint(g.condition)})", g.status, g.doc))
    line("int status = APO_OK;")
    n_free = len(free) + sum(n for _, n in looped)
    if n_free > 1:
        # One test, not one branch per element: a chain of a hundred isfinite branches costs
        # more than the work of a small kernel, and makes the compiler take the work behind it
        # for cold code. The sum of the inputs is finite when each one is (an inf or a NaN
        # carries into it), one addition per input; only when it is not (an input is not
        # finite, or finite ones overflowed) is the exact sum of x - x formed. The long
        # arrays go in loops of fixed trip count, which the compiler vectorises.
        # lanes: a multiple of the vector width that divides the arrays if one does (6 for the
        # obstacles' 3-vectors); the arrays of one size share a loop, their rest goes with the
        # scalars
        lanes = min(FIN_LANES, len(free) // 2)
        if looped:
            lanes = next((k for k in (6, 4) if all(n % k == 0 for _, n in looped)), FIN_LANES)
            for name, n in looped:
                free += [f"{name}[{i}]" for i in range(n - n % lanes, n)]
            sizes: dict[int, list[str]] = {}
            for name, n in looped:
                sizes.setdefault(n - n % lanes, []).append(name)

        def sums(term, decl: bool) -> None:
            # the partial sums start at 0 where loops follow, else at the first inputs
            first = [pr.literal(0.0)] * lanes if looped else [term(x) for x in free[:lanes]]
            rest = list(free) if looped else free[lanes:]
            for j in range(lanes):
                line(f"{real + ' ' if decl else ''}fin_{j} = {first[j]};")
            for i, x in enumerate(rest):
                line(f"fin_{i % lanes} = fin_{i % lanes} + {term(x)};")
            for n, group in (sizes.items() if looped else ()):
                line(f"for (fin_k = 0; fin_k < {n}; fin_k += {lanes}) {{")
                for name in group:
                    for j in range(lanes):
                        x = f"{name}[fin_k + {j}]" if j else f"{name}[fin_k]"
                        line(f"    fin_{j} = fin_{j} + {term(x)};")
                line("}")

        line("/* the inputs without a bound: their sum is finite when each of them is */")
        if looped:
            line("int fin_k;")
        sums(lambda x: x, True)
        total = [f"fin_{j}" for j in range(lanes)]
        while len(total) > 1:
            total = [f"({total[i]} + {total[i + 1]})" if i + 1 < len(total) else total[i]
                     for i in range(0, len(total), 2)]
        total_c = total[0][1:-1] if total[0].startswith("(") else total[0]
        line(f"if (!(isfinite({total_c}))) {{")
        depth[0] += 1
        line("/* or finite ones overflowed it: x - x is 0 for a finite x and NaN otherwise */")
        sums(lambda x: f"({x} - {x})", False)
        depth[0] -= 1
        line("}")
        ops["add"] += n_free - 1
        ops["other"] += 1
        free_c = [f"isfinite({total_c})"]
    else:
        free_c = [f"isfinite({x})" for x in free]
        ops["other"] += len(free)
    hot = free_c + hot
    finite = free_c + finite
    if hot or guard_c:
        bounded = any(a.bound is not None for a in read + list(kernel.inputs))
        what = "the inputs are inside the envelope" if bounded or guard_c else "the inputs are finite"
        line(f"/* {what}{': ' + '; '.join(d for _, _, d in guard_c) if guard_c else ''} */")
        line(f"if (!({' && '.join(hot + [c for c, _, _ in guard_c])})) {{")
        depth[0] += 1
        add_status("ERR_NONFINITE")
        if not bounded and not guard_c:
            line("status = APO_ERR_NONFINITE;")
        else:
            # told apart only on failure: the success path pays for one test
            line(f"if (!({' && '.join(finite)})) {{")
            line("    status = APO_ERR_NONFINITE;")
            tail = guard_c if bounded else guard_c[:-1]
            # the last alternative is what is left when the test failed on finite inputs
            last = "ERR_DOMAIN" if bounded else guard_c[-1][1]
            while tail and tail[-1][1] == last:
                tail = tail[:-1]
            for c, st, _ in tail:
                line(f"}} else if (!{c}) {{")
                line(f"    status = APO_{st};")
                add_status(st)
            line("} else {")
            line(f"    status = APO_{last};")
            add_status(last)
            line("}")
        depth[0] -= 1
        line("} else {")
        depth[0] += 1

    # Entries equal to an earlier one are that one (value numbering over the named steps), then
    # one CSE over the whole body: what two steps share (the first RK4 stage and the step's own
    # Y + Z, the goal offset of a stage's Y + Z and of its bracket) is computed once. Each
    # temporary is emitted just before the first statement that uses it, so a failing guard
    # skips the work of what comes after it.
    steps, alias = share_lets(steps)
    pairs = []
    for a in kernel.outputs:
        for i, e in enumerate(kernel.results[a.name]):
            pairs.append((f"{a.name}[{i}]", sp.sympify(e).xreplace(alias)))
    # the new state goes to locals first: it is stored only once everything is known finite
    nxt = []
    for m in members:
        if m.name in kernel.state_results:
            for i, e in enumerate(kernel.state_results[m.name]):
                pairs.append((f"next_{m.name}_{i}", sp.sympify(e).xreplace(alias)))
                nxt.append((f"state->{m.name}" + (f"[{i}]" if m.shape else ""), f"next_{m.name}_{i}"))
    exprs: list[sp.Expr] = []
    at: list[int] = []
    for step in steps:
        at.append(len(exprs))
        if isinstance(step, Let):
            exprs.extend(step.exprs)
        elif isinstance(step, Solve):
            exprs.extend(sp.sympify(e) for e in list(step.a) + list(step.b))
        elif isinstance(step, Plan):
            exprs.extend(sp.sympify(e) for _, es in step.operands() for e in es)
    out_at = len(exprs)
    exprs.extend(e for _, e in pairs)
    repl, reduced = sp.cse(exprs, symbols=temps, order="canonical")
    # SymPy's CSE names the negation of a single symbol (r - o becomes -o - tmp, tmp = -r):
    # put those back, a negation folds into the subtraction that uses it
    back: dict[sp.Symbol, sp.Expr] = {}
    kept = []
    for t, e in repl:
        e = e.xreplace(back) if back else e
        if e.is_Atom or (e.is_Mul and len(e.args) == 2 and e.args[0] == -1 and e.args[1].is_Atom):
            back[t] = e
        else:
            kept.append((t, e))
    if back:
        repl, reduced = kept, [e.xreplace(back) for e in reduced]
    # a saturation prints as a conditional that writes its operand twice: a compound operand
    # becomes a temporary first
    repl, reduced = _name_bound_operands(repl, reduced, temps)
    tdef = dict(repl)
    rank = {t: i for i, (t, _) in enumerate(repl)}
    emitted: set[sp.Symbol] = set()

    def need(es) -> None:
        """Emit the temporaries ``es`` use that are not emitted yet, each after those it uses
        (a depth-first walk in post-order, without recursion: chains are long)."""
        def deps(e) -> list:
            return sorted((s for s in e.free_symbols if s in tdef and s not in emitted), key=rank.__getitem__)

        for root in deps(sp.Tuple(*es)) if es else []:
            stack = [(root, iter(deps(tdef[root])))]
            while stack:
                t, it = stack[-1]
                if t in emitted:
                    stack.pop()
                    continue
                child = next(it, None)
                if child is not None:
                    if child not in emitted:
                        stack.append((child, iter(deps(tdef[child]))))
                    continue
                stack.pop()
                ops.update(count_ops(tdef[t]))
                line(f"const {real} {pr.doprint(t)} = {pr.doprint(tdef[t])};")
                emitted.add(t)

    def assign(lhs: str, e: sp.Expr, decl: bool) -> None:
        ops.update(count_ops(e))
        line(f"{'const ' + real + ' ' if decl else ''}{lhs} = {pr.doprint(e)};")

    helpers: dict[str, str] = {}
    for step, k in zip(steps, at):
        if isinstance(step, Solve):
            n, m = step.b.rows, step.b.cols
            fname = f"apo_gauss_solve_{n}_{m}" if step.checked else f"apo_gauss_elim_{n}_{m}"
            helpers[fname] = gauss_solver(n, m, real, step.checked)
            tag = step.x[0].name.rsplit("_", 2)[0]
            ins = [(f"{tag}_a[{i}]", reduced[k + i]) for i in range(n * n)]
            ins += [(f"{tag}_b[{i}]", reduced[k + n * n + i]) for i in range(n * m)]
            if step.doc:
                line(f"/* {step.doc} */")
            line(f"{real} {tag}_a[{n * n}];")
            line(f"{real} {tag}_b[{n * m}];")
            need([e for _, e in ins])
            for lhs, e in ins:
                assign(lhs, e, False)
            ops.update({"add": n * (n - 1) * (2 * n - 1) // 6 + m * n * (n - 1),
                        "mul": n * (n - 1) * (2 * n - 1) // 6 + m * n * (n - 1), "div": n * (n - 1) // 2 + n * m,
                        "other": n * (n - 1) // 2 + 2 * n})
            if step.checked:
                fail_branch(f"{fname}({tag}_a, {tag}_b, {pr.literal(step.tol)}) != 0", step.status)
            else:
                line(f"{fname}({tag}_a, {tag}_b); /* certified over the envelope: see the notes */")
            for i, sym in enumerate(step.x):
                line(f"const {real} {sym.name} = {tag}_b[{i}];")
            continue
        if isinstance(step, Plan):
            fname = plan_c.name(step.nodes, step.iterations, step.keepout_intervals)
            tol = {"tol_residual": step.tol_residual, "tol_gap": step.tol_gap, "gap_floor": step.gap_floor,
                   "mu_floor": step.mu_floor, "gap_rounding": step.gap_rounding,
                   "regularization": step.regularization}
            helpers[fname] = plan_c.solver(step.phi, step.gamma, step.nodes, step.iterations, real, tol,
                                           step.keepout_intervals)
            line(f"/* {step.doc} */")
            ins, pos, call = [], k, []
            for opname, es in step.operands():
                if len(es) == 1:
                    ins.append((f"pl_{opname}", reduced[pos]))
                else:
                    line(f"{real} pl_{opname}[{len(es)}];")
                    ins.extend((f"pl_{opname}[{i}]", reduced[pos + i]) for i in range(len(es)))
                call.append(f"pl_{opname}")
                pos += len(es)
            need([e for _, e in ins])
            for lhs, e in ins:
                assign(f"{real} {lhs}" if "[" not in lhs else lhs, e, False)
            line(f"{real} pl_out[{len(step.x)}];")
            ops.update(plan_c.op_counts(step.nodes, step.iterations, step.phi, step.gamma, step.keepout_intervals))
            fail_branch(f"{fname}({', '.join(call)}, pl_out) == 0", step.status)
            for i, sym in enumerate(step.x):
                line(f"const {real} {sym.name} = pl_out[{i}];")
            continue
        if isinstance(step, Guard):
            ops.update(count_ops(step.condition))
            line(f"/* {step.doc} */")
            fail_branch(pr.doprint(step.condition), step.status)
        else:
            if step.doc:
                line(f"/* {step.doc} */")
            # the temporaries of the whole step first, in CSE order, then its entries: the libm
            # calls of a step come before the products that use them, so that fewer values are
            # live across a call (x86-64 keeps no floating-point register across one; saa_stm:
            # 952 -> 908 instructions per call)
            # (by chunks whose entries do not use each other: a temporary may use an entry)
            chunk: list[int] = []
            defined: set = set()

            def flush() -> None:
                need([reduced[k + i] for i in chunk])
                for i in chunk:
                    assign(step.symbols[i].name, reduced[k + i], True)

            for i, s in enumerate(step.symbols):
                if _uses(reduced[k + i], defined, tdef):
                    flush()
                    chunk, defined = [], set()
                chunk.append(i)
                defined.add(s)
            flush()

    line("/* outputs" + (" and the new state" if nxt else "") + " */")
    for lhs, _ in pairs:
        if lhs.startswith("next_"):
            line(f"{real} {lhs};")
    written = [(lhs, reduced[out_at + i]) for i, (lhs, _) in enumerate(pairs)]
    # every value first, then the stores: no store through an output pointer comes before a
    # read of an input array or the state (the compiler cannot know that they do not alias).
    # With scalar inputs only, each output is stored as soon as it is known: fewer values live
    # at once (36 of an STM would spill)
    if kernel.state is None and all(not a.shape for a in kernel.inputs):
        for lhs, e in written:
            need([e])
            assign(lhs, e, False)
    else:
        need([e for _, e in written])
        for lhs, e in written:
            assign(lhs, e, False)
    # the test reads the values where they are (a named local rather than the output just stored)
    computed = [(pr.doprint(e) if e.is_Symbol else lhs) for lhs, e in written if not e.is_Number]
    if computed and kernel.checks_result:
        # x - x is 0 for finite x and NaN otherwise: one isfinite on a balanced sum of them
        terms = [f"({x} - {x})" for x in computed]
        while len(terms) > 1:
            terms = [f"({terms[i]} + {terms[i + 1]})" if i + 1 < len(terms) else terms[i]
                     for i in range(0, len(terms), 2)]
        line("/* the outputs are finite (an input or the state read carries no bound) */")
        fail_branch(f"isfinite({terms[0]})", "ERR_RESULT")
        ops["add"] += 2 * len(computed) - 1
        ops["other"] += 1
    if nxt:
        line("/* commit the new state */")
        for dst, src in nxt:
            line(f"{dst} = {src};")
    while depth[0] > 0:
        depth[0] -= 1
        line("}")
    if len(statuses) > 1 and kernel.outputs:
        line("if (status != APO_OK) {")
        for a in kernel.outputs:
            for i in range(a.size):
                line(f"    {a.name}[{i}] = {pr.literal(0.0)};")
        line("}")
    line("return status;")
    f = CFunction(
        name=PREFIX + kernel.name,
        family=kernel.family,
        summary=kernel.summary,
        signature=c_signature(kernel, precision),
        body=body,
        ops={k: int(ops.get(k, 0)) for k in OP_KINDS},
        statuses=statuses,
        helpers=helpers,
        inputs=[_arg_doc(a) for a in kernel.inputs],
        outputs=[_arg_doc(a) for a in kernel.outputs],
        equations=list(kernel.equations),
        notes=list(kernel.notes),
        state=_state_doc(kernel, precision),
        manifest={},
    )
    f.manifest = manifest_entry(kernel, f, precision)
    return f


def _arg_doc(a: Arg) -> dict:
    return {"name": a.name, "shape": list(a.shape), "size": a.size, "units": a.units, "doc": a.doc,
            "role": a.role}


def _state_doc(kernel: Kernel, precision: str) -> dict | None:
    if kernel.state is None:
        return None
    st = kernel.state
    return {"type_name": st.type_name, "c_type": c_state_type(kernel), "doc": st.doc,
            "reads": kernel.state_reads, "c_declaration": c_struct(st, precision),
            "members": [_arg_entry(m, "state", precision) for m in st.members]}


def gauss_solver(n: int, m: int, real: str, checked: bool = True) -> str:
    """C of a fixed-size solve a x = b (b overwritten by x) with partial pivoting.

    Checked: returns 0 when the smallest pivot is at most ``tol`` times the largest. Unchecked
    (a void function without the pivot test): for the solves derive/certify.py proves
    nonsingular over the envelope. Every loop runs a number of times fixed by n and m.
    """
    fabs = "fabsf" if real == "float" else "fabs"
    z = "0.0f" if real == "float" else "0.0"
    if checked:
        head = f"static int apo_gauss_solve_{n}_{m}({real} a[{n * n}], {real} b[{n * m}], {real} tol)"
        pivots = f"""
    {real} pmin = {z};
    {real} pmax = {z};"""
        track = f"""
        {{
            const {real} piv = {fabs}(a[(k * {n}) + k]);
            pmin = ((k == 0) || (piv < pmin)) ? piv : pmin;
            pmax = (piv > pmax) ? piv : pmax;
            if (!(piv > {z})) {{
                return 0;
            }}
        }}"""
        test = """
    if (!(pmin > (tol * pmax))) {
        return 0;
    }"""
        end = "\n    return 1;"
    else:
        head = f"static void apo_gauss_elim_{n}_{m}({real} a[{n * n}], {real} b[{n * m}])"
        pivots = track = test = end = ""
    return f"""{head}
{{
    int i;
    int j;
    int k;{pivots}
    for (k = 0; k < {n}; ++k) {{
        int p = k;
        for (i = k + 1; i < {n}; ++i) {{
            if ({fabs}(a[(i * {n}) + k]) > {fabs}(a[(p * {n}) + k])) {{
                p = i;
            }}
        }}
        if (p != k) {{
            for (j = 0; j < {n}; ++j) {{
                const {real} tmp = a[(k * {n}) + j];
                a[(k * {n}) + j] = a[(p * {n}) + j];
                a[(p * {n}) + j] = tmp;
            }}
            for (j = 0; j < {m}; ++j) {{
                const {real} tmp = b[(k * {m}) + j];
                b[(k * {m}) + j] = b[(p * {m}) + j];
                b[(p * {m}) + j] = tmp;
            }}
        }}{track}
        for (i = k + 1; i < {n}; ++i) {{
            const {real} f = a[(i * {n}) + k] / a[(k * {n}) + k];
            for (j = k; j < {n}; ++j) {{
                a[(i * {n}) + j] -= f * a[(k * {n}) + j];
            }}
            for (j = 0; j < {m}; ++j) {{
                b[(i * {m}) + j] -= f * b[(k * {m}) + j];
            }}
        }}
    }}{test}
    for (k = {n} - 1; k >= 0; --k) {{
        for (j = 0; j < {m}; ++j) {{
            {real} acc = b[(k * {m}) + j];
            for (i = k + 1; i < {n}; ++i) {{
                acc -= a[(k * {n}) + i] * b[(i * {m}) + j];
            }}
            b[(k * {m}) + j] = acc / a[(k * {n}) + k];
        }}
    }}{end}
}}
"""


def _arg_entry(a: Arg, direction: str, precision: str) -> dict:
    return {
        "name": a.name,
        "direction": direction,
        "c_type": (_ctype(precision) if not a.shape else f"{_ctype(precision)}[{a.size}]"),
        "shape": list(a.shape),
        "role": a.role,
        "units": a.units,
        "doc": a.doc,
        "runtime": True,
    }


def manifest_entry(k: Kernel, f: CFunction, precision: str) -> dict:
    return {
        "name": f.name,
        "family": k.family,
        "header": f"{PREFIX}{k.family}.h",
        "summary": k.summary,
        "c_signature": f.signature + ";",
        "arguments": [_arg_entry(a, "in", precision) for a in k.inputs]
        + [_arg_entry(a, "out", precision) for a in k.outputs],
        "returns": {"c_type": "int", "statuses": [PREFIX.upper() + s for s in f.statuses]},
        "on_failure": "all outputs set to zero" + ("; the state is left unchanged" if k.state is not None else ""),
        **({"state": {"c_type": c_state_type(k), "reads": k.state_reads,
                      "writes": [m.name for m in k.state.members if m.name in k.state_results]}}
           if k.state is not None else {}),
        "equations": list(k.equations),
        "ops": f.ops,
        "precision": precision,
        "envelope": envelope_entry(k),
        "accuracy": dict(k.accuracy),
        "generation_parameters": k.generation_parameters,
        "notes": list(k.notes),
    }


def envelope_entry(k: Kernel) -> dict:
    """The certified envelope: a closed range per input element (null: any finite value), the
    further conditions on the inputs, and the checks that exclude the singular sets inside (a solve
    certified at generation has no check, so it excludes nothing)."""
    lead, rest = _input_guards(k, list(k.steps))
    bounds = {a.name: (list(a.bound) if a.bound is not None else None) for a in k.inputs}
    return {
        "inputs": bounds,
        "conditions": [g.doc for g in lead],
        "excluded": [f"{s.doc} ({PREFIX.upper()}{s.status})" for s in rest
                     if isinstance(s, Guard) or (isinstance(s, Solve) and s.checked)],
        "outputs_finite": "by the envelope" if not k.checks_result else f"tested ({PREFIX.upper()}ERR_RESULT)",
    }


def _env() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["add_prefix"] = lambda s: PREFIX.upper() + s
    # a number as short as it can be written and still read back exactly
    env.filters["num"] = lambda x: f"{x:g}" if float(f"{x:g}") == x else repr(float(x))
    return env


def render(config: Config, funcs: list[CFunction], record: dict | None = None) -> dict[str, str]:
    """File name -> content of the whole generated tree from lowered functions (nothing written);
    ``record`` is the output folder's measurement record (apogen.measured), whose measurements of
    the same code go into the manifest and the README."""
    from apogen import measured

    precision = config.precision
    entries = [dict(f.manifest, measured=measured.entry(record or {}, f.name, measured.code_digest(f)))
               for f in funcs]
    env = _env()
    families: dict[str, list[CFunction]] = {}
    for f in funcs:
        families.setdefault(f.family, []).append(f)
    ctx = {
        "version": __version__,
        "precision": precision,
        "real": _ctype(precision),
        "statuses": [(PREFIX.upper() + n, i, d) for i, (n, d) in enumerate(STATUS)],
        "families": sorted(families),
    }
    files: dict[str, str] = {}
    files[f"{PREFIX}status.h"] = env.get_template("status.h.j2").render(**ctx)
    for fam, fs in sorted(families.items()):
        helpers = {}
        for f in fs:
            helpers.update(f.helpers)
        structs = {}
        for f in fs:
            if f.state is not None:
                structs.setdefault(f.state["type_name"], f.state["c_declaration"])
        fctx = dict(ctx, family=fam, functions=fs, guard=f"{PREFIX.upper()}{fam.upper()}_H",
                    structs=list(structs.values()),
                    helpers=[helpers[k] for k in sorted(helpers)])
        files[f"{PREFIX}{fam}.h"] = env.get_template("family.h.j2").render(**fctx)
        files[f"{PREFIX}{fam}.c"] = env.get_template("family.c.j2").render(**fctx)
    from apogen import goldens

    selftest = goldens.selftest_context(funcs, precision)
    files[f"{PREFIX}selftest.h"] = env.get_template("selftest.h.j2").render(selftest=selftest, **ctx)
    files[f"{PREFIX}selftest.c"] = env.get_template("selftest.c.j2").render(selftest=selftest, **ctx)
    sources = [f"{PREFIX}{fam}.c" for fam in sorted(families)]
    st_sources = [f"{PREFIX}selftest.c"]
    files["apogen.mk"] = env.get_template("apogen.mk.j2").render(sources=sources, selftest_sources=st_sources, **ctx)
    files["apogen.cmake"] = env.get_template("apogen.cmake.j2").render(sources=sources, selftest_sources=st_sources,
                                                                       **ctx)
    files["README.md"] = env.get_template("README.md.j2").render(functions=funcs, entries=entries, **ctx)
    manifest = {
        "generator": f"apogen {__version__}",
        "precision": precision,
        "c_standard": "C99",
        "libraries": ["m"],
        #: every file of this generation (a later generation removes those it no longer makes)
        "files": sorted([*files, "manifest.json"]),
        "conventions": {
            "prefix": PREFIX,
            "arrays": "row-major, flattened",
            "arguments": "inputs first (const), outputs last; outputs must not alias inputs",
            "state_order": "[x y z xdot ydot zdot]: x radial (out), y along-track, z orbit normal; "
            "elliptic model: rates are d/dtheta",
            "returns": "int status, 0 on success",
        },
        "statuses": {PREFIX.upper() + n: {"value": i, "doc": d} for i, (n, d) in enumerate(STATUS)},
        "types": {f.state["c_type"]: {
            "header": f"{PREFIX}{f.family}.h",
            "c_declaration": f.state["c_declaration"],
            "doc": f.state["doc"],
            "members": f.state["members"],
        } for f in funcs if f.state is not None},
        "configuration": config_summary(config),
        #: the versions of the packages whose output the generated bytes depend on
        "derivation_inputs": derivation_inputs(),
        "selftest": selftest["manifest"],
        "functions": entries,
        #: each file's SHA-256 (apogen overwrites or removes only a file that still has it); the
        #: manifest's own is that of this text with its own digest zeroed
        "sha256": {**{n: output.sha256(files[n]) for n in sorted(files)}, "manifest.json": "0" * 64},
    }
    text = json.dumps(manifest, indent=2, sort_keys=False) + "\n"
    own = output.sha256(text)
    files["manifest.json"] = text.replace(f'"manifest.json": "{"0" * 64}"', f'"manifest.json": "{own}"', 1)
    return files


#: the packages whose versions can change the generated bytes (derivation, certification,
#: high-precision goldens, templates)
DERIVATION_PACKAGES = ("sympy", "mpmath", "numpy", "jinja2")


def derivation_inputs() -> dict[str, str]:
    """Package name -> installed version, for ``DERIVATION_PACKAGES``."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in DERIVATION_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "unknown"
    return out


def config_summary(config: Config) -> dict:
    return {
        "precision": config.precision,
        "saa": {"inertia": [list(r) for r in config.saa.inertia], "omega_t": list(config.saa.omega_t)},
        "tpbvp": {"singular_tol": config.singular_tol},
        "lq": [dataclasses.asdict(i) for i in config.lq],
        "lq_series": dataclasses.asdict(config.series),
        "lq_elliptic": dataclasses.asdict(config.lq_elliptic),
        "guidance": {k: dataclasses.asdict(v) for k, v in sorted(config.guidance.items())},
    }
