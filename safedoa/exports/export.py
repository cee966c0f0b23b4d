"""The certificate conditions for other verifiers: SMT2 for dReal, VNN-LIB + ONNX for
alpha-beta-CROWN (the tools of the paper's Section X and Table I).

A `verify.Condition` "for all x in [lo, hi]: premise(x) => conclusion(x)" is exported as the
search for a counterexample,

    exists x in [lo, hi]:  premise(x)  and  not conclusion(x),

so `unsat` (dReal) or `safe`/`unsat` (alpha-beta-CROWN) means the condition holds. The
conclusion is negated limit by limit: not(lo <= h <= hi) is h < lo or h > hi (for a strict
limit, h <= lo or h >= hi).

- SMT2 (`dreal FILE.smt2`): every function is written out as one term (no `let`, though
  dReal's parser accepts it: one term per function keeps the file readable by the small
  parser below); numbers are the shortest decimals that read back as the same float64.
- ONNX + VNN-LIB: one ONNX model maps X (1 x n) to Y (1 x m), the functions the conditions
  use (`outputs`: W_N(f(x)) - W_N(x), W_N(x), g_j(x), V_P(x), f_i(x), the order of the
  authors' specifications); one VNN-LIB property per condition. VNN-LIB has only <= and >=:
  a strict h > hi is written h >= hi, which asks for more (a point with h = hi counts as a
  counterexample too), so "no counterexample" stays sound. The model is float64 by default:
  float32 rounding of W_N(f(x)) - W_N(x) reaches about 1e-6, the size of the certificates'
  smallest margins (`float32_margins` measures both, and `safedoa export` warns).
- One alpha-beta-CROWN configuration per property, `abcrown_NAME.yaml`, with absolute paths
  (so it runs from any directory), `double_fp` for a float64 model, and the incomplete stage
  off for a property that is an OR of ANDs (which that stage refuses).

`parse_sexpr`, `smt2_counterexample` and `vnnlib_counterexample` read the files back (a
small parser, used by the tests) and say whether a point satisfies the exported formula.
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import torch

from ..base.fileio import atomic_write
from ..certificates.lyapunov import StepDifference
from ..enclosures.bounds import SymbolicFunction
from ..enclosures.netbounds import NetworkFunction
from ..problem.symbolic import evaluate
from ..search.verify import Condition, Limit

ORDER = ("dW", "Wf", "W", "g", "V", "dV", "f", "dL", "L")  # output order: the authors' Y0 = dW, Y1 = W, then g, V


def outputs(conditions) -> list[str]:
    """Names of the functions the conditions use, in the order of the ONNX outputs."""
    used = {name for c in conditions for name in c.used()}
    key = lambda name: (next(i for i, p in enumerate(ORDER) if name.startswith(p)), name)  # noqa: E731
    return sorted(used, key=key)


# ---- terms: one walker, any arithmetic (SMT2 text, dReal expressions) --------------------

def _decimal(v: float) -> str:
    """The shortest decimal (no exponent) that reads back as the float64 v; never -0.0."""
    v = float(v) + 0.0
    if not math.isfinite(v):
        raise ValueError(f"cannot export the non-finite number {v}")
    return np.format_float_positional(v, unique=True, trim="0")


def _num(v: float) -> str:
    """A float64 as an SMT-LIB decimal that reads back exactly (negatives as (- d))."""
    return f"(- {_decimal(-v)})" if v < 0 else _decimal(v)


class ScalarNetwork:
    """`network` for arithmetic on scalar terms: W_N written out neuron by neuron."""

    def network(self, mlp, inputs):
        return _network_terms(mlp, inputs, self)


class Smt2Ops(ScalarNetwork):
    """`symbolic.evaluate` arithmetic that writes SMT2 terms."""

    def const(self, value, like=None):
        return _num(value)

    def add(self, a, b):
        return f"(+ {a} {b})"

    def sum(self, terms):
        return terms[0] if len(terms) == 1 else f"(+ {' '.join(terms)})"

    def mul(self, a, b):
        return f"(* {a} {b})"

    def pow_int(self, a, k):
        if k == 0:
            return "1.0"
        p = a if abs(k) == 1 else f"(^ {a} {abs(k)})"
        return p if k > 0 else f"(/ 1.0 {p})"

    def __getattr__(self, name):  # sqrt, sin, cos, tan, exp, log, tanh, atan, abs
        return lambda a: f"({name} {a})"


def _network_terms(mlp, inputs, ops):
    """W_N at the terms `inputs`: tanh after every layer but the last."""
    h = list(inputs)
    for k, (W, b) in enumerate(zip(mlp.weights, mlp.biases)):
        z = [ops.sum([ops.mul(ops.const(W[j, i]), h[i]) for i in range(len(h))] + [ops.const(b[j])])
             for j in range(W.shape[0])]
        h = z if k == len(mlp.weights) - 1 else [ops.tanh(t) for t in z]
    return h[0]


def function_term(fn, x, ops):
    """The scalar function `fn` (SymbolicFunction, NetworkFunction or the step difference of
    a Lyapunov candidate, written as L(f(x)) - L(x)) as a term in the terms x of a box's
    columns (the states, then any disturbances theta, which f alone reads), in the arithmetic
    of `ops` (which also provides `network(mlp, inputs)`)."""
    if isinstance(fn, StepDifference):
        fn = fn.parts["diff"]
    if isinstance(fn, SymbolicFunction):
        return evaluate(fn.expr, dict(zip(fn.states, x)), ops)
    if isinstance(fn, NetworkFunction):
        xs = x[:len(fn.states)]  # W_N reads the states
        if fn.kind == "W":
            return ops.network(fn.mlp, xs)
        wf = ops.network(fn.mlp, evaluate(list(fn.f), dict(zip(fn.axes, x)), ops))
        if fn.kind == "Wf":
            return wf
        return ops.add(wf, ops.mul(ops.const(-1.0), ops.network(fn.mlp, xs)))
    raise TypeError(f"cannot export a function of type {type(fn).__name__}")


def _comparisons(lim: Limit, fails: bool):
    """[(op, level)]: the comparisons that make up a limit, or (fails=True) the ways it fails."""
    below, above = (("<=", ">=") if lim.strict else ("<", ">")) if fails else \
        ((">", "<") if lim.strict else (">=", "<="))
    return [(below, lim.lo)] * (lim.lo > -math.inf) + [(above, lim.hi)] * (lim.hi < math.inf)


def holds(lim: Limit):
    """The comparisons [(op, bound)] that say the limit holds (SMT2's operators)."""
    return _comparisons(lim, fails=False)


def violations(lim: Limit):
    """The comparisons [(op, bound)] of which one says the limit fails."""
    return _comparisons(lim, fails=True)


# ---- SMT2 ----------------------------------------------------------------------------------

def smt2(cond: Condition) -> str:
    """The counterexample search for `cond` as an SMT2 script for dReal."""
    n = cond.lo.size
    x = [f"x{i}" for i in range(n)]
    ops = Smt2Ops()
    term = {name: function_term(cond.functions[name], x, ops) for name in cond.used()}
    lines = [f"; safedoa export of {cond.name}",
             "; exists x in the box: premise(x) and not conclusion(x).",
             "; unsat: the condition holds; delta-sat: a box that may hold a counterexample.",
             "(set-logic QF_NRA)"]
    lines += [f"(declare-fun {v} () Real)" for v in x]
    for v, lo, hi in zip(x, cond.lo, cond.hi):
        lines += [f"(assert (<= {_num(lo)} {v}))", f"(assert (<= {v} {_num(hi)}))"]
    for lim in cond.premise:
        lines += [f"; premise {lim}"] + [f"(assert ({op} {term[lim.fn]} {_num(c)}))" for op, c in holds(lim)]
    fails = [f"({op} {term[lim.fn]} {_num(c)})" for lim in cond.conclusion for op, c in violations(lim)]
    lines += ["; not conclusion: " + ", ".join(map(str, cond.conclusion)),
              f"(assert (or {' '.join(fails)}))" if len(fails) > 1 else f"(assert {fails[0]})",
              "(check-sat)", "(exit)"]
    return "\n".join(lines) + "\n"


# ---- ONNX ------------------------------------------------------------------------------------

class _OnnxGraph:
    """`symbolic.evaluate` arithmetic that appends ONNX nodes; values are tensor names."""

    def __init__(self, dtype):
        from onnx import helper

        self.helper, self.dtype = helper, np.dtype(dtype)
        self.nodes, self.inits, self.k = [], [], 0

    def _name(self, base):
        self.k += 1
        return f"{base}_{self.k}"

    def node(self, op, *inputs, **attrs):
        out = self._name(op.lower())
        self.nodes.append(self.helper.make_node(op, list(inputs), [out], **attrs))
        return out

    def tensor(self, value, dtype=None):
        from onnx import numpy_helper

        name = self._name("c")
        self.inits.append(numpy_helper.from_array(np.asarray(value, dtype or self.dtype), name))
        return name

    def const(self, value, like=None):
        return self.tensor(value)

    def add(self, a, b):
        return self.node("Add", a, b)

    def mul(self, a, b):
        return self.node("Mul", a, b)

    def pow_int(self, a, k):
        if k == 0:
            return self.const(1.0)
        p = a
        for _ in range(abs(k) - 1):
            p = self.mul(p, a)
        return p if k > 0 else self.node("Div", self.const(1.0), p)

    def __getattr__(self, name):  # sqrt, sin, cos, tan, exp, log, tanh, atan, abs
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda a: self.node(name.capitalize(), a)

    def network(self, mlp, inputs):
        """W_N of the 1 x 1 tensors `inputs`, concatenated to a row (MatMul, Add, Tanh)."""
        h = self.node("Concat", *inputs, axis=1)
        for k, (W, b) in enumerate(zip(mlp.weights, mlp.biases)):
            h = self.add(self.node("MatMul", h, self.tensor(W.T)), self.tensor(b))  # 1-D bias, as auto_LiRPA needs
            if k < len(mlp.weights) - 1:
                h = self.tanh(h)
        return h


def onnx_model(functions: dict, names: list[str], n: int, dtype="float32"):
    """ONNX model X (1 x n) -> Y (1 x len(names)), Y_k = functions[names[k]](X)."""
    import onnx
    from onnx import TensorProto, helper

    g = _OnnxGraph(dtype)
    x = [g.node("Slice", "X", g.tensor([i], np.int64), g.tensor([i + 1], np.int64), g.tensor([1], np.int64))
         for i in range(n)]
    cols = [function_term(functions[name], x, g) for name in names]
    g.nodes.append(helper.make_node("Concat", cols, ["Y"], axis=1))
    elem = {np.dtype("float32"): TensorProto.FLOAT, np.dtype("float64"): TensorProto.DOUBLE}[g.dtype]
    graph = helper.make_graph(g.nodes, "safedoa", [helper.make_tensor_value_info("X", elem, [1, n])],
                              [helper.make_tensor_value_info("Y", elem, [1, len(names)])], g.inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)],
                              producer_name="safedoa", doc_string="Y = " + ", ".join(names))
    onnx.checker.check_model(model)
    return model


# ---- VNN-LIB ------------------------------------------------------------------------------

def _vnnlib_clauses(cond: Condition, names: list[str]) -> tuple[list[str], list[str]]:
    """(premise comparisons, one comparison per way the conclusion fails) over Y = names."""
    y = {name: f"Y_{k}" for k, name in enumerate(names)}
    op = {"<": "<=", "<=": "<=", ">": ">=", ">=": ">="}  # VNN-LIB: non-strict only (see module doc)
    prem = [f"({op[o]} {y[lim.fn]} {_decimal(c)})" for lim in cond.premise for o, c in holds(lim)]
    fails = [f"({op[o]} {y[lim.fn]} {_decimal(c)})" for lim in cond.conclusion for o, c in violations(lim)]
    return prem, fails


def or_of_ands(cond: Condition) -> bool:
    """Whether the VNN-LIB property of `cond` is an OR of several ANDs of more than one output
    constraint, which alpha-beta-CROWN's incomplete stage refuses ("for each property in OR,
    only one clause supported so far")."""
    prem, fails = _vnnlib_clauses(cond, outputs([cond]))
    return len(fails) > 1 and len(prem) > 0


def vnnlib(cond: Condition, names: list[str]) -> str:
    """The counterexample search for `cond` as a VNN-LIB property over X and Y = names."""
    n = cond.lo.size
    lines = [f"; safedoa export of {cond.name}", "; outputs: " + ", ".join(f"Y_{k} = {nm}" for k, nm in enumerate(names)),
             "; the property holds when no X satisfies every assertion (unsat / safe)."]
    lines += [f"(declare-const X_{i} Real)" for i in range(n)]
    lines += [f"(declare-const Y_{k} Real)" for k in range(len(names))]
    for i in range(n):
        lines += [f"(assert (>= X_{i} {_decimal(cond.lo[i])}))", f"(assert (<= X_{i} {_decimal(cond.hi[i])}))"]
    prem, fails = _vnnlib_clauses(cond, names)
    lines.append("(assert (or " + " ".join(f"(and {' '.join(prem + [f])})" for f in fails) + "))")
    return "\n".join(lines) + "\n"


# ---- float32 rounding against the margins ----------------------------------------------

class NumpyOps(ScalarNetwork):
    """`symbolic.evaluate` arithmetic on numpy arrays of one dtype, in the order the ONNX
    graph computes (every constant rounded to that dtype first)."""

    def __init__(self, dtype):
        self.t = np.dtype(dtype).type

    def const(self, value, like=None):
        return self.t(value)

    def add(self, a, b):
        return a + b

    def sum(self, terms):
        total = terms[0]
        for t in terms[1:]:
            total = total + t
        return total

    def mul(self, a, b):
        return a * b

    def pow_int(self, a, k):
        p = self.t(1.0)
        for _ in range(abs(k)):
            p = p * a
        return p if k >= 0 else self.t(1.0) / p

    def __getattr__(self, name):  # sqrt, sin, cos, tan, exp, log, tanh, atan, abs
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(np, {"atan": "arctan"}.get(name, name))


def float32_margins(conditions: dict, points: int = 4096, seed: int = 0, descend: int = 256) -> dict:
    """For each condition, the limit of its conclusion whose float32 rounding error comes
    closest to its margin: {"function", "float32_error", "margin", "points"}. The error of a
    function is the largest |float32 - float64| at `points` uniform points of the box, in the
    order of the ONNX graph (`NumpyOps`); the margin is the limit's smallest slack where the
    premise holds, over those points and over `descend` more found by gradient steps from the
    tightest of them towards a violation (`verify.ascend`). Both are estimates (the true
    smallest margin can only be smaller); a float32 verdict proves little where the error is
    not well below the margin."""
    from ..search.verify import ascend

    out = {}
    gen = np.random.default_rng(seed)
    for key, cond in conditions.items():
        x = gen.uniform(cond.lo, cond.hi, (points, cond.lo.size))
        err = {}
        for name in cond.used():
            exact = function_term(cond.functions[name], list(x.T), NumpyOps(np.float64))
            rounded = function_term(cond.functions[name], list(x.T.astype(np.float32)), NumpyOps(np.float32))
            err[name] = float(np.nanmax(np.abs(np.asarray(rounded, np.float64) - np.asarray(exact, np.float64))))

        def slacks(pts):
            with torch.no_grad():
                v = {name: cond.functions[name](pts) for name in cond.used()}
            prem = torch.ones(pts.shape[0], dtype=torch.bool)
            for lim in cond.premise:
                prem &= lim.holds(v[lim.fn])
            return prem, [lim.slack(v[lim.fn], v[lim.fn]) for lim in cond.conclusion]

        pts = torch.from_numpy(x)
        prem, sl = slacks(pts)
        tight = torch.where(prem, torch.stack(sl).min(0).values, torch.inf)
        start = pts[torch.argsort(tight)[:descend]]
        lo, hi = (torch.from_numpy(np.broadcast_to(v, start.shape).copy()) for v in (cond.lo, cond.hi))
        pts = torch.cat([pts, ascend(cond, start, lo, hi, steps=30)])
        prem, sl = slacks(pts)
        worst = None
        for lim, slack in zip(cond.conclusion, sl):
            keep = prem & (slack >= 0)
            margin = float(slack[keep].min()) if bool(keep.any()) else math.inf
            entry = {"function": lim.fn, "float32_error": err[lim.fn], "margin": margin, "points": points + descend}
            if worst is None or entry["float32_error"] * worst["margin"] > worst["float32_error"] * margin:
                worst = entry
        out[key] = worst
    return out


# ---- files -----------------------------------------------------------------------------

README = """# {title}

Exported by `safedoa export` ({system}, model {model}). Each file asks for a counterexample
of one condition of a certificate (the Proposition's (a), (b), (c) of paper Section X-B, (s)
of safedoa's shell form, or (q) of the quadratic certificate of Section X-A): `unsat` /
`safe` means the condition holds; a `sat` answer names a point to re-check with `safedoa
verify`. Inputs after the states are disturbances theta, bounded by Theta: a counterexample
may pick any theta there, so `unsat` proves the condition for every theta.

| condition | SMT2 (dReal) | VNN-LIB (alpha-beta-CROWN) | alpha-beta-CROWN configuration |
|---|---|---|---|
{rows}

Levels: {levels}.

ONNX model `model.onnx` ({dtype}): input X (1 x {n}) = ({states}); output Y (1 x {m}):
{outputs}

Run them from any directory (the paths below and in the configurations are absolute; after
moving this folder, export again). Tried with dReal 4.21.6.2 and alpha-beta-CROWN of January
2025 (auto_LiRPA 0.6.0), on the CPU:

{commands}

Each `abcrown_NAME.yaml` selects the input-split branch and bound that alpha-beta-CROWN uses
for low-dimensional inputs{dtype_note}. A property that is an OR of ANDs (several ways to fail,
each with a premise) runs with `enable_incomplete_verification: false`, since that stage
refuses it. Strict inequalities are written non-strict in VNN-LIB (a point on the boundary
counts as a counterexample, so `safe` stays sound).
"""

ABCROWN_YAML = """# alpha-beta-CROWN configuration for {name} (safedoa export); paths are absolute
general:
  device: cpu
  complete_verifier: bab
  double_fp: {double}
  enable_incomplete_verification: {incomplete}
model:
  onnx_path: {onnx}
  input_shape: [1, {n}]
specification:
  vnnlib_path: {vnnlib}
solver:
  bound_prop_method: crown
bab:
  timeout: 3600
  branching:
    method: sb
    input_split:
      enable: true
"""


def abcrown_yaml(name: str, cond: Condition, folder: Path, dtype: str) -> str:
    """The alpha-beta-CROWN configuration of one exported property (absolute paths)."""
    folder = Path(folder).resolve()
    return ABCROWN_YAML.format(name=name, double=str(np.dtype(dtype) == np.float64).lower(),
                               incomplete=str(not or_of_ands(cond)).lower(), onnx=folder / "model.onnx",
                               n=cond.lo.size, vnnlib=folder / f"{name}.vnnlib")


def export(conditions: dict, out, formats=("smt2", "vnnlib"), title="safedoa export",
           system="", model="", levels="", dtype="float64") -> list[Path]:
    """Write `conditions` ({"a": Condition, ...}) to the folder `out`: NAME.smt2,
    NAME.vnnlib and abcrown_NAME.yaml per condition, model.onnx and README.md. Returns the
    files written."""
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    conds = list(conditions.values())
    names = outputs(conds)
    functions = {k: fn for c in conds for k, fn in c.functions.items()}
    files, commands = {}, []
    if "smt2" in formats:
        files |= {f"{k}.smt2": smt2(c).encode() for k, c in conditions.items()}
        commands += [f"    dreal --precision 1e-4 --model {out / f'{k}.smt2'}" for k in conditions]
    if "vnnlib" in formats:
        files |= {f"{k}.vnnlib": vnnlib(c, names).encode() for k, c in conditions.items()}
        files |= {f"abcrown_{k}.yaml": abcrown_yaml(k, c, out, dtype).encode() for k, c in conditions.items()}
        files["model.onnx"] = onnx_model(functions, names, conds[0].lo.size, dtype).SerializeToString()
        commands += [f"    python ABCROWN/complete_verifier/abcrown.py --config {out / f'abcrown_{k}.yaml'}"
                     for k in conditions]
        commands.append("\n(ABCROWN: where alpha-beta-CROWN is cloned.)")
    first = next(iter(conds[0].functions.values()))
    rows = "\n".join(f"| {c.name} | `{k}.smt2` | `{k}.vnnlib` | `abcrown_{k}.yaml` |" for k, c in conditions.items())
    outs = "\n".join(f"- Y_{k} = {functions[nm].name or nm}" for k, nm in enumerate(names))
    dtype_note = " (`double_fp: true`: the model is float64)" if np.dtype(dtype) == np.float64 else \
        " (float32: check its rounding against the margins, which `safedoa export` prints)"
    files["README.md"] = README.format(title=title, system=system, model=model, rows=rows, levels=levels,
                                       dtype=dtype, n=conds[0].lo.size, m=len(names), outputs=outs,
                                       commands="\n".join(commands), dtype_note=dtype_note,
                                       states=", ".join(map(str, getattr(first, "axes", first.states)))).encode()
    written = []
    for name, data in files.items():
        written.append(atomic_write(out / name, lambda fh, d=data: fh.write(d)))
    return written


# ---- reading the files back ------------------------------------------------------------

def parse_sexpr(text: str) -> list:
    """S-expressions of an SMT2 / VNN-LIB file as nested lists of strings (comments dropped)."""
    tokens = " ".join(line.split(";", 1)[0] for line in text.splitlines()).replace("(", " ( ").replace(")", " ) ")
    stack = [[]]
    for tok in tokens.split():
        if tok == "(":
            stack.append([])
        elif tok == ")":
            if len(stack) == 1:
                raise ValueError("unbalanced ')'")
            done = stack.pop()
            stack[-1].append(done)
        else:
            stack[-1].append(tok)
    if len(stack) != 1:
        raise ValueError("unbalanced '('")
    return stack[0]


_FUNCS = {"tanh": math.tanh, "sin": math.sin, "cos": math.cos, "tan": math.tan, "exp": math.exp,
          "log": math.log, "sqrt": math.sqrt, "abs": abs, "atan": math.atan}
CMP = {"<": lambda a, b: a < b, "<=": lambda a, b: a <= b, ">": lambda a, b: a > b,  # SMT2's, in floats
       ">=": lambda a, b: a >= b, "=": lambda a, b: a == b}


def eval_term(t, env: dict):
    """Value (float or bool) of a parsed SMT2 / VNN-LIB term at the point `env`."""
    if isinstance(t, str):
        return env[t] if t in env else float(t)
    head, args = t[0], t[1:]
    if head == "and":
        return all(eval_term(a, env) for a in args)
    if head == "or":
        return any(eval_term(a, env) for a in args)
    if head == "not":
        return not eval_term(args[0], env)
    v = [eval_term(a, env) for a in args]
    if head in CMP:
        return CMP[head](v[0], v[1])
    if head == "+":
        return math.fsum(v)
    if head == "-":
        return -v[0] if len(v) == 1 else v[0] - math.fsum(v[1:])
    if head == "*":
        return math.prod(v)
    if head == "/":
        return v[0] / math.prod(v[1:])
    if head in ("^", "pow"):
        return v[0] ** v[1]
    if head in _FUNCS:
        return _FUNCS[head](v[0])
    raise ValueError(f"unknown operation {head!r}")


@functools.lru_cache(maxsize=16)  # a script is read back at many points: parsed once
def _script(text: str, kinds: frozenset):
    cmds = parse_sexpr(text)
    declared = [c[1] for c in cmds if c[0] in kinds]
    asserts = [c[1] for c in cmds if c[0] == "assert"]
    return declared, asserts


def smt2_counterexample(text: str, x) -> bool:
    """Does the point x satisfy every assertion of the SMT2 script (is it a counterexample)?"""
    declared, asserts = _script(text, frozenset({"declare-fun", "declare-const"}))
    env = dict(zip(declared, map(float, x)))
    return all(eval_term(a, env) for a in asserts)


def vnnlib_counterexample(text: str, x, y) -> bool:
    """Do the input x and the model's output y satisfy every assertion of the property?"""
    declared, asserts = _script(text, frozenset({"declare-const"}))
    env = {f"X_{i}": float(v) for i, v in enumerate(x)} | {f"Y_{k}": float(v) for k, v in enumerate(y)}
    missing = [d for d in declared if d not in env]
    if missing:
        raise ValueError(f"no value for {', '.join(missing)}")
    return all(eval_term(a, env) for a in asserts)
