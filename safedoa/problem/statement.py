"""What a certificate proves, as data: its statement.

A certificate proves "the region R is a safe ROA of x+ = f(x) with S = {x : g_j(x) < 1 for
all j} and the box X". The statement is everything that sentence needs, recorded in the
certificate itself, so that a reviewer reads it there and `safedoa check` proves it without
running any code the certificate names:

- the states x_1 .. x_n and the equilibrium (the origin);
- the map f, the obstacles g_j and, where a core uses one, the Lyapunov candidate L;
- the box X, the step dt and the alpha(x) = a |x|^2 that W_N was trained for (no condition
  depends on alpha: it says which Zubov equation (Section V, eq. (1)) the network solves);
- where the system has disturbances, the box Theta of theta: the map is x+ = f(x, theta) and
  every claim holds for every sequence (theta_k) in Theta (book, chapter 10). The key
  "disturbances" is written only then, so that a nominal statement and its digest are as
  they were before disturbances existed;
- where the system has inputs, the box U of u: the map is x+ = f(x, u), and a certificate of
  it proves a region together with its controller (book, chapter 11); "inputs" is written
  only then.

Expressions are stored as a list of nodes, each a JSON list naming an operation and
pointing to earlier nodes by index (a shared sub-expression is stored once):

    ["sym", "x1"]          a state (declared in "states") or a disturbance
    ["int", 3]             an integer          ["rat", 1, 4]      the rational 1/4
    ["float", "0x1.999999999999ap-4"]          a float64, exactly (`float.hex`)
    ["pi"], ["E"]          the constants
    ["add", i, j, ...]     a sum               ["mul", i, j, ...] a product
    ["pow", i, k]          an integer power    ["pow", i, 1, 2]   sqrt; ["pow", i, -1, 2]
    ["sin", i]             one of the functions of `safedoa.problem.symbolic.FUNCTIONS`

`Statement.of_json` rebuilds the expressions from these nodes alone, with sympy's own
constructors (never `eval`, `exec`, `sympify` of a string or `pickle`). An unknown node, a
name that is not a state, a forward reference, a non-finite number, or a statement beyond
the fixed limits below is refused in one line (`StatementError`), before anything is built
whose size those limits do not bound. A statement is read only in its canonical form (the
one `to_json` writes), so that its digest, the sha256 of that form, names it.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import textwrap
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import sympy as sp

from .symbolic import FUNCTIONS, UnsupportedExpression, check_supported, closed_loop

FORMAT = "safedoa-statement/1"
MAX_STATES = 32       # states of a system
MAX_NODES = 100_000   # nodes of all the expressions of one statement
MAX_DEPTH = 64        # nodes on the longest path from an expression to a state or a number
MAX_TREE = 50_000     # nodes of f, g, alpha and L written out as trees (a shared node counted each time)
MAX_ARGS = 10_000     # arguments of one sum or product
MAX_POWER = 64        # |k| of an integer power, also after sympy combines powers
MAX_DIGITS = 64       # digits of an integer, a numerator or a denominator
MAX_TEXT = 64         # characters of a name or of a float's hex form

_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_FUNCTION_OF = {name: fn for fn, name in FUNCTIONS.items()}  # "sin" -> sp.sin
_CONSTANTS = {"pi": sp.pi, "E": sp.E}


class StatementError(ValueError):
    """A statement that is malformed, beyond the limits, or not the one expected."""


@dataclass(frozen=True, eq=False)
class Statement:
    """The system a certificate is about (see the module docstring).

    Args:
        name: the system's name.
        states: the state symbols.
        f: the map, one expression per state.
        g: the obstacles g_j; S = {x : g_j(x) < 1 for all j}.
        box: the box X, one (lo, hi) per state.
        dt: the discretisation step, or None for a map.
        alpha: alpha(x), the running cost W_N was trained for (informational).
        lyapunov: the Lyapunov candidate L of a core, or None.
        disturbances: (theta, lo, hi) per disturbance (symbols of f only), or ().
        inputs: (u, lo, hi) per input (symbols of f only), or ().
    """

    name: str
    states: tuple
    f: tuple
    g: tuple
    box: tuple
    dt: float | None
    alpha: sp.Expr
    lyapunov: sp.Expr | None = None
    disturbances: tuple = ()
    inputs: tuple = ()

    @classmethod
    def of(cls, system, alpha: float | None = None, lyapunov: bool = True) -> "Statement":
        """The statement of a `safedoa.System`: alpha(x) = `alpha` |x|^2 (default dt, the
        paper's alpha; the learner records its own in the model's metadata). `lyapunov`:
        whether the system's candidate L is part of it (a certificate that proves a core of L)."""
        a = alpha if alpha is not None else (system.dt or 1.0)
        return cls(system.name, tuple(system.states), tuple(system.f), tuple(system.g),
                   tuple((float(lo), float(hi)) for lo, hi in system.domain), system.dt,
                   sp.Float(float(a)) * sum(s**2 for s in system.states),
                   system.lyapunov if lyapunov else None,
                   tuple((s, float(lo), float(hi)) for s, lo, hi in system.disturbances),
                   tuple((s, float(lo), float(hi)) for s, lo, hi in system.inputs))

    # ---- the data form ----------------------------------------------------------------------
    def to_json(self) -> dict:
        """The canonical JSON form: nodes shared by all expressions, in a fixed order."""
        nodes, index = [], {}

        def walk(e, depth=0):
            if e in index:
                return index[e]
            if depth > MAX_DEPTH:
                raise StatementError(f"system {self.name!r}: an expression is nested deeper than {MAX_DEPTH}")
            node = _node(e, [walk(a, depth + 1) for a in _children(e)])
            nodes.append(node)
            index[e] = len(nodes) - 1
            return index[e]

        exprs = {"f": [walk(e) for e in self.f], "g": [walk(e) for e in self.g], "alpha": walk(self.alpha),
                 "lyapunov": None if self.lyapunov is None else walk(self.lyapunov)}
        out = {"format": FORMAT, "name": self.name, "states": [str(s) for s in self.states],
               "equilibrium": [0] * len(self.states), "box": [list(b) for b in self.box], "dt": self.dt,
               "nodes": nodes, **exprs}
        if self.disturbances:
            out["disturbances"] = [[str(s), lo, hi] for s, lo, hi in self.disturbances]
        if self.inputs:
            out["inputs"] = [[str(s), lo, hi] for s, lo, hi in self.inputs]
        return out

    @cached_property
    def digest(self) -> str:
        """sha256 of the canonical form (`to_json`, keys sorted, no spaces)."""
        return digest_of(self.to_json())

    @classmethod
    def of_json(cls, data) -> "Statement":
        """The statement a JSON form records, refused (`StatementError`) where it is not one."""
        if not isinstance(data, dict):
            raise StatementError("the statement is not a JSON object")
        if data.get("format") != FORMAT:
            raise StatementError(f"the statement's format is {data.get('format')!r}, not {FORMAT!r}")
        missing = [k for k in ("name", "states", "equilibrium", "box", "dt", "nodes", "f", "g", "alpha", "lyapunov")
                   if k not in data]
        if missing:
            raise StatementError(f"the statement lacks {', '.join(missing)}")
        states = data["states"]
        if not isinstance(states, list) or not 0 < len(states) <= MAX_STATES:
            raise StatementError(f"the statement's states must be a list of 1 to {MAX_STATES} names")
        for s in states:
            if not (isinstance(s, str) and len(s) <= MAX_TEXT and _NAME.match(s)):
                raise StatementError(f"state {_short(s)} is not a name (a letter, then letters, digits or _)")
        if len(set(states)) != len(states):
            raise StatementError("the statement declares a state twice")
        n = len(states)
        if data["equilibrium"] != [0] * n:
            raise StatementError(f"the equilibrium must be the origin, [0] * {n}, got {_short(data['equilibrium'])}")
        box = _box(data["box"], n)
        dt = data["dt"]
        if dt is not None and not (_real(dt) and 0 < dt):
            raise StatementError(f"dt must be a positive finite number or null, got {_short(dt)}")
        if not isinstance(data["name"], str) or len(data["name"]) > 200 or not data["name"].isprintable():
            raise StatementError("the statement's name must be a string of at most 200 printable characters")
        theta = _parameters(data.get("disturbances", []), states, "disturbance")
        inputs = _parameters(data.get("inputs", []), states + [t for t, _, _ in theta], "input")
        params = [t for t, _, _ in theta + inputs]
        built, size = _build(data["nodes"], states + params)
        f = _refs(data["f"], built, "f", n)
        g = _refs(data["g"], built, "g", None)
        alpha = _refs([data["alpha"]], built, "alpha", 1)[0]
        L = None if data["lyapunov"] is None else _refs([data["lyapunov"]], built, "lyapunov", 1)[0]
        roots = data["f"] + data["g"] + [data["alpha"]] + ([] if L is None else [data["lyapunov"]])
        if sum(size[i] for i in roots) > MAX_TREE:  # before any tree is walked (a DAG of 100 nodes can hold 2^50)
            raise StatementError(f"the statement's expressions, written out as trees, have more than {MAX_TREE} "
                                 "nodes (shared nodes counted each time they are used)")
        symbols = set(sp.Symbol(s) for s in states)
        for label, exprs in (("f", f), ("g", g), ("alpha", [alpha]), ("lyapunov", [] if L is None else [L])):
            for j, e in enumerate(exprs):  # only f is a function of theta and u
                _check_built(e, f"{label}[{j}]", symbols | ({sp.Symbol(t) for t in params} if label == "f" else set()))
        out = cls(data["name"], tuple(sp.Symbol(s) for s in states), tuple(f), tuple(g), box,
                  None if dt is None else float(dt), alpha, L, tuple((sp.Symbol(t), lo, hi) for t, lo, hi in theta),
                  tuple((sp.Symbol(t), lo, hi) for t, lo, hi in inputs))
        if out.to_json() != data:
            raise StatementError("the statement is not in its canonical form (the one certify writes): "
                                 "its digest would not name it")
        return out

    # ---- use ------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def theta(self) -> tuple:
        """The disturbance symbols (empty without disturbances)."""
        return tuple(s for s, _, _ in self.disturbances)

    @property
    def lo(self) -> np.ndarray:
        return np.array([b[0] for b in self.box], float)

    @property
    def hi(self) -> np.ndarray:
        return np.array([b[1] for b in self.box], float)

    def system(self):
        """The `safedoa.System` of this statement (validated as any system is)."""
        from .systems import System

        return System(self.name, self.states, self.f, self.box, self.g, self.dt, lyapunov=self.lyapunov,
                      disturbances={s: (lo, hi) for s, lo, hi in self.disturbances},
                      inputs={s: (lo, hi) for s, lo, hi in self.inputs})

    def closed_loop(self, K) -> "Statement":
        """The statement of x+ = f(x, K x) with the bound K x in U among its obstacles
        (`safedoa.problem.symbolic.closed_loop`, as `System.closed_loop` builds it): what a
        controlled certificate's core and grown cells of the feedback prove."""
        f, g = closed_loop(self.f, self.g, self.states, self.inputs, K)
        return dataclasses.replace(self, name=f"{self.name}_closed_loop", f=f, g=g, inputs=())

    def mismatch(self, other: "Statement") -> str | None:
        """None if `other` states the same (the same states, f, g, L and dt: structurally,
        else after sympy simplifies their difference to 0), else the field that differs."""
        if [str(s) for s in self.states] != [str(s) for s in other.states]:
            return f"the states differ: {', '.join(map(str, self.states))} here, {', '.join(map(str, other.states))} there"
        if self.dt != other.dt:
            return f"dt differs: {self.dt} here, {other.dt} there"
        if self.disturbances != other.disturbances:
            text = lambda d: ", ".join(f"{s} in [{lo:g}, {hi:g}]" for s, lo, hi in d) or "none"  # noqa: E731
            return f"the disturbances differ: {text(self.disturbances)} here, {text(other.disturbances)} there"
        if self.inputs != other.inputs:
            text = lambda d: ", ".join(f"{s} in [{lo:g}, {hi:g}]" for s, lo, hi in d) or "none"  # noqa: E731
            return f"the inputs differ: {text(self.inputs)} here, {text(other.inputs)} there"
        if len(self.g) != len(other.g):
            return f"the number of obstacles g differs: {len(self.g)} here, {len(other.g)} there"
        if (self.lyapunov is None) != (other.lyapunov is None):
            return "one has a Lyapunov candidate L and the other has none"
        pairs = [(f"f[{i}]", a, b) for i, (a, b) in enumerate(zip(self.f, other.f))]
        pairs += [(f"g[{j}]", a, b) for j, (a, b) in enumerate(zip(self.g, other.g))]
        if self.lyapunov is not None:
            pairs.append(("the Lyapunov candidate L", self.lyapunov, other.lyapunov))
        for label, a, b in pairs:
            if a != b and sp.simplify(sp.expand(a - b)) != 0:
                return f"{label} differs: {_text(a)} here, {_text(b)} there"
        return None

    def lines(self, width: int = 80) -> list[str]:
        """The statement in words, as the paper writes it, at most `width` characters a line."""
        s = ", ".join(map(str, self.states))
        box = " x ".join(f"[{lo:g}, {hi:g}]" for lo, hi in self.box)
        if self.disturbances:
            t = ", ".join(map(str, self.theta))
            out = [f"system {self.name}: x+ = f(x, theta), x = ({s}), theta = ({t})",
                   "  equilibrium 0 for every theta; theta_k is any point of Theta at every step, Theta = "
                   + " x ".join(f"[{lo:g}, {hi:g}]" for _, lo, hi in self.disturbances)]
        elif self.inputs:
            u = ", ".join(str(v) for v, _, _ in self.inputs)
            out = [f"system {self.name}: x+ = f(x, u), x = ({s}), u = ({u})",
                   "  equilibrium 0 at u = 0; u_k is chosen in U = "
                   + " x ".join(f"[{lo:g}, {hi:g}]" for _, lo, hi in self.inputs)]
        else:
            out = [f"system {self.name}: x+ = f(x), x = ({s}), equilibrium 0"]
        out += [f"  {x}+ = {_text(e)}" for x, e in zip(self.states, self.f)]
        if self.g:
            out.append("safe set S = {x : g_j(x) < 1 for all j}")
            out += [f"  g{j} = {_text(e)}" for j, e in enumerate(self.g)]
        else:
            out.append("safe set S = R^n (no obstacle)")
        out.append(f"box X = {box}")
        out.append(f"dt = {self.dt if self.dt is not None else 'none (a map)'}, alpha(x) = {_text(self.alpha)}")
        if self.lyapunov is not None:
            out.append(f"Lyapunov candidate L = {_text(self.lyapunov)}")
        wrapped = []
        for line in out:
            lead = " " * (len(line) - len(line.lstrip()) + 4)
            wrapped += textwrap.wrap(line, width, subsequent_indent=lead, break_on_hyphens=False) or [""]
        return wrapped


def digest_of(data: dict) -> str:
    """sha256 of a statement's JSON form, keys sorted and no spaces."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


# ---- writing: sympy -> nodes ----------------------------------------------------------------

def _children(e) -> tuple:
    if isinstance(e, sp.Pow):
        return (e.base,)
    if isinstance(e, (sp.Add, sp.Mul)) or e.func in FUNCTIONS:
        return e.args
    return ()


def _node(e, kids: list) -> list:
    if e.is_Symbol:
        return ["sym", str(e)]
    if e.is_Integer:
        return ["int", int(e)]
    if e.is_Rational:
        return ["rat", int(e.p), int(e.q)]
    if e.is_Float:
        if e._prec > 53:
            raise StatementError(f"the constant {e} has more than double precision: write it as a Rational")
        return ["float", float(e).hex()]
    for name, c in _CONSTANTS.items():
        if e == c:
            return [name]
    if isinstance(e, sp.Add):
        return ["add", *kids]
    if isinstance(e, sp.Mul):
        return ["mul", *kids]
    if isinstance(e, sp.Pow):
        k = e.exp
        if k.is_Integer:
            return ["pow", *kids, int(k)]
        if k in (sp.Rational(1, 2), sp.Rational(-1, 2)):
            return ["pow", *kids, int(k.p), 2]
    if e.func in FUNCTIONS:
        return [FUNCTIONS[e.func], *kids]
    raise StatementError(f"{_text(e)} uses an operation a statement cannot record "
                         "(see safedoa.problem.symbolic.check_supported)")


# ---- reading: nodes -> sympy ----------------------------------------------------------------

def _build(nodes, states: list) -> list:
    """The sympy value of every node, after checking the whole list's shape and limits, and
    the size of each node's expression written out as a tree."""
    if not isinstance(nodes, list):
        raise StatementError("the statement's nodes must be a list")
    if len(nodes) > MAX_NODES:
        raise StatementError(f"the statement has {len(nodes)} expression nodes, more than the limit {MAX_NODES}")
    known = set(states)
    depth, size = [0] * len(nodes), [0] * len(nodes)
    for k, node in enumerate(nodes):  # shape, references, depth and tree size first: nothing is built yet
        kids = _shape(node, k, known)
        depth[k] = 1 + max((depth[i] for i in kids), default=0)
        size[k] = min(MAX_TREE + 1, 1 + sum(size[i] for i in kids))  # a shared node counted each time
        if depth[k] > MAX_DEPTH:
            raise StatementError(f"node {k}: the expression is nested deeper than the limit {MAX_DEPTH}")
    values = []
    for node in nodes:
        op, a = node[0], node[1:]
        if op == "sym":
            v = sp.Symbol(a[0])
        elif op == "int":
            v = sp.Integer(a[0])
        elif op == "rat":
            v = sp.Rational(a[0], a[1])
        elif op == "float":
            v = sp.Float(float.fromhex(a[0]))
        elif op in _CONSTANTS:
            v = _CONSTANTS[op]
        elif op == "add":
            v = sp.Add(*(values[i] for i in a))
        elif op == "mul":
            v = sp.Mul(*(values[i] for i in a))
        elif op == "pow":
            v = sp.Pow(values[a[0]], sp.Integer(a[1]) if len(a) == 2 else sp.Rational(a[1], 2))
        else:
            v = _FUNCTION_OF[op](values[a[0]])
        values.append(v)
    return values, size


def _shape(node, k: int, states: set) -> list:
    """The earlier nodes `node` (node k) refers to; a malformed node is refused."""
    if not isinstance(node, list) or not node or not isinstance(node[0], str):
        raise StatementError(f"node {k} is not a list that starts with an operation's name")
    op, a = node[0], node[1:]
    where = f"node {k} ({_short(op)})"
    if op == "sym":
        if len(a) != 1 or a[0] not in states:
            raise StatementError(f"{where}: {_short(a[0] if a else None)} is not a declared state or disturbance")
        return []
    if op == "int":
        if len(a) != 1 or not _int(a[0]):
            raise StatementError(f"{where}: not an integer of at most {MAX_DIGITS} digits")
        return []
    if op == "rat":
        if len(a) != 2 or not (_int(a[0]) and _int(a[1])) or a[1] < 2 or math.gcd(a[0], a[1]) != 1:
            raise StatementError(f"{where}: not a rational p/q in lowest terms (q >= 2, at most {MAX_DIGITS} digits)")
        return []
    if op == "float":
        if len(a) != 1 or not isinstance(a[0], str) or len(a[0]) > MAX_TEXT:
            raise StatementError(f"{where}: not a float's hex form")
        try:
            v = float.fromhex(a[0])
        except (ValueError, OverflowError):
            raise StatementError(f"{where}: {_short(a[0])} is not a float's hex form") from None
        if not math.isfinite(v):
            raise StatementError(f"{where}: the constant {_short(a[0])} is not finite")
        return []
    if op in _CONSTANTS:
        if a:
            raise StatementError(f"{where}: a constant takes no arguments")
        return []
    if op in ("add", "mul"):
        if not 2 <= len(a) <= MAX_ARGS:
            raise StatementError(f"{where}: a sum or product takes 2 to {MAX_ARGS} arguments")
        return _earlier(a, k, where)
    if op == "pow":
        if len(a) == 2 and _int(a[1]) and abs(a[1]) <= MAX_POWER:
            return _earlier(a[:1], k, where)
        if len(a) == 3 and a[2] == 2 and a[1] in (1, -1) and type(a[1]) is int:
            return _earlier(a[:1], k, where)
        raise StatementError(f"{where}: the exponent must be an integer k with |k| <= {MAX_POWER}, 1/2 or -1/2, "
                             f"got {_short(a[1:])}")
    if op in _FUNCTION_OF:
        if len(a) != 1:
            raise StatementError(f"{where}: a function takes one argument")
        return _earlier(a, k, where)
    raise StatementError(f"node {k}: unknown operation {_short(op)}; a statement knows "
                         f"sym, int, rat, float, pi, E, add, mul, pow and {', '.join(sorted(_FUNCTION_OF))}")


def _earlier(refs, k: int, where: str) -> list:
    for i in refs:
        if type(i) is not int or not 0 <= i < k:
            raise StatementError(f"{where}: argument {_short(i)} is not the index of an earlier node")
    return list(refs)


def _refs(refs, built: list, label: str, count: int | None) -> list:
    """The expressions `refs` (node indices) name; `count` of them where it is fixed."""
    if not isinstance(refs, list) or (count is not None and len(refs) != count) or len(refs) > MAX_NODES:
        raise StatementError(f"the statement's {label} must be {count if count else 'a list of'} node indices")
    for i in refs:
        if type(i) is not int or not 0 <= i < len(built):
            raise StatementError(f"the statement's {label} names node {_short(i)}, which is not there")
    return [built[i] for i in refs]


def _check_built(e, where: str, symbols: set) -> None:
    """What sympy built must be what the engine evaluates, with powers inside the limit (sympy
    combines x * x * ... and (x^a)^b into one power)."""
    try:
        check_supported(e, where)
    except UnsupportedExpression as exc:
        raise StatementError(str(exc)) from None
    for p in e.atoms(sp.Pow):
        if p.exp.is_Integer and abs(int(p.exp)) > MAX_POWER:
            raise StatementError(f"{where}: the power {_text(p)} is beyond the limit |k| <= {MAX_POWER}")
    extra = e.free_symbols - symbols
    if extra:
        raise StatementError(f"{where} uses {sorted(map(str, extra))}, which are not states")


def _box(box, n: int) -> tuple:
    if not (isinstance(box, list) and len(box) == n and all(isinstance(b, list) and len(b) == 2 for b in box)):
        raise StatementError(f"the box X must be {n} pairs [lo, hi]")
    for i, (lo, hi) in enumerate(box):
        if not (_real(lo) and _real(hi) and lo < 0 < hi):
            raise StatementError(f"the box X along state {i} must be finite numbers lo < 0 < hi, "
                                 f"got {_short([lo, hi])}")
    return tuple((float(lo), float(hi)) for lo, hi in box)


def _parameters(spec, taken: list, what: str) -> list:
    """The recorded disturbances or inputs (`what`) [[name, lo, hi], ...], refused where a
    name is not one, is a state (or another name `taken`) or is declared twice, or an
    interval is not finite lo <= hi (for an input, lo < 0 < hi)."""
    if not isinstance(spec, list) or len(spec) > MAX_STATES:
        raise StatementError(f"the statement's {what}s must be a list of at most {MAX_STATES} [name, lo, hi]")
    out = []
    for d in spec:
        if not (isinstance(d, list) and len(d) == 3 and isinstance(d[0], str) and len(d[0]) <= MAX_TEXT
                and _NAME.match(d[0])):
            raise StatementError(f"{what} {_short(d)} is not [name, lo, hi]")
        name, lo, hi = d
        if name in taken or name in [t for t, _, _ in out]:
            raise StatementError(f"the {what} {name} is also a state or declared twice")
        if not (_real(lo) and _real(hi) and lo <= hi) or (what == "input" and not lo < 0 < hi):
            need = "lo < 0 < hi" if what == "input" else "lo <= hi"
            raise StatementError(f"the {what} {name}'s interval must be finite numbers {need}, got {_short([lo, hi])}")
        out.append((name, float(lo), float(hi)))
    return out


def _int(v) -> bool:
    return type(v) is int and abs(v) < 10**MAX_DIGITS


def _real(v) -> bool:
    return type(v) in (int, float) and math.isfinite(v)


def _short(v) -> str:
    """A value for a message: its repr, cut to 60 characters."""
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def _text(e) -> str:
    """An expression as the paper would write it (floats in their shortest form)."""
    return sp.sstr(e, full_prec=False)
