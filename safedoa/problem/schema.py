"""The certificate file's schema: every field of CERT.json, its type and what it means, once.

`certify` (`safedoa.certificates.pipeline`) writes a `Certificate`; `safedoa.certificates.certfile`
adds the files' fields; the checker's reader (`safedoa.check.reader`) validates a file
against it (`problems`) before it types the claim, and every other reader (`region`, `plots`,
`report`, `cli`) reads the fields declared here (tests/test_schema.py holds both). The types
are JSON's: `float` is any JSON number (inf and NaN kept: finiteness is an obligation of the
checker, not a matter of type), `int` an integer, `list[float]` a list of numbers.

Versions (`FORMAT`):

- `safedoa-certificate/1`: the claim and its evidence, no statement;
- `safedoa-certificate/2`: with the statement of what is proved (`safedoa.problem.statement`) and
  its digest; later fields (`kernels`, `partial`) are optional, so an older file of version 2
  still reads.

The claim rests on `P`, `c1`, `c2_quadratic`, `quadratic`'s `eps`, `B_radius` and `theta`, `form`,
`verified`, `c2`, `w1`, `w2`, `eps`, `lyapunov` and `growth`, with the statement; the rest
records how the certificate was made (`request`, `times`, `areas`, `levels`, `conditions`,
`kernels`) and is read by no obligation.
"""
import types
import typing
from typing import Any, NotRequired, TypedDict

FORMAT = "safedoa-certificate/2"  # what a certificate file's "format" says


class Quadratic(TypedDict):
    """The quadratic certificate {V_P <= c2} of Section X-A (`quadratic.QuadraticCertificate`):
    V_P(x) = x^T P x, B = [-B_radius, B_radius] inside S with V_P <= c1 on it, decrease with
    margin `eps` on c1 <= V_P <= c2; `c2_max` the paper's bound from B, `c2_upper` the first
    level found to fail; `theta`: the disturbance box it holds for."""

    eps: float
    B_radius: list[float]
    system: NotRequired[str]
    P: NotRequired[list[list[float]]]
    c1: NotRequired[float]
    c2_max: NotRequired[float]
    c2: NotRequired[float]
    c2_upper: NotRequired[float | None]
    method: NotRequired[str]
    status: NotRequired[str]
    leaves: NotRequired[int]
    min_margin: NotRequired[float | None]
    counterexample: NotRequired[list[float] | None]
    boxes: NotRequired[int]
    time_s: NotRequired[float | None]
    times: NotRequired[dict[str, float]]
    theta: NotRequired[dict]


class Lyapunov(TypedDict):
    """The Lyapunov core {x in X : L(x) <= level} (`lyapunov.LyapunovLevel`), decrease margin
    `eps`; level -inf: none certified (and no margin needed)."""

    level: float
    eps: NotRequired[float]
    expr: NotRequired[str]
    first_failed: NotRequired[float | None]
    verifications: NotRequired[int]
    boxes: NotRequired[int]
    search_s: NotRequired[float]
    status: NotRequired[str | None]


class Growth(TypedDict):
    """The growth by verified backward reachability (`grow.GrownRegion.summary`): a grid of
    `shape` cells over [lo, hi], horizons 1..`steps`, cells split at most `split` times,
    enclosures affine (`affine`) of `order`; the rest counts what was grown and how."""

    shape: list[int]
    lo: list[float]
    hi: list[float]
    steps: int
    split: NotRequired[int]
    order: NotRequired[int]
    affine: NotRequired[bool]
    pad: NotRequired[float]
    width_cap: NotRequired[float]
    screen: NotRequired[int]
    cells_per_split: NotRequired[list[int]]
    core_cells: NotRequired[int]
    grown_cells: NotRequired[int]
    grown_volume: NotRequired[float]
    rounds: NotRequired[int]
    added_per_round: NotRequired[list[int]]
    fixed_point: NotRequired[bool]
    stop: NotRequired[str]
    screened_out: NotRequired[int]
    times: NotRequired[dict]
    controls: NotRequired[list[list[float]]]  # with inputs: the candidate controls u_C, by index


class Evidence(TypedDict):
    """What CERT.leaves.npz holds: leaf boxes per condition, grown cells, the most splits."""

    leaves: dict[str, int]
    cells: int
    splits: int


class Network(TypedDict):
    """The shape of W_N: n states, the widths of its hidden layers."""

    hidden: list[int]
    n: int


class Control(TypedDict):
    """The feedback of a certificate of a system with inputs: u = K x on the core (K: one row
    per input), u_C of its cell on a grown cell (`Growth.controls`, the leaves file's
    cells_control)."""

    K: list[list[float]]


class Certificate(TypedDict):
    """CERT.json. The names are the paper's: P, c1 and `c2_quadratic` (its c2) of Section
    X-A; c2, w1, w2, eps of Section X-B; `form` "paper" ((a), (b), (c)) or "shell" ((s),
    ours), `region` the set it certifies in words; `verified`: the neural levels are proved."""

    model_file: str | None
    P: list[list[float]]
    c1: float
    c2_quadratic: float
    quadratic: Quadratic
    w2: float | None
    format: NotRequired[str]
    form: NotRequired[str]
    region: NotRequired[str]
    system: NotRequired[str]
    network: NotRequired[Network | None]
    c2: NotRequired[float | None]
    w1: NotRequired[float | None]
    c2_b: NotRequired[float | None]
    eps: NotRequired[float | None]
    levels: NotRequired[dict]       # the level searches (`certificate.ShellLevel.summary`, ...)
    conditions: NotRequired[dict[str, dict]]  # each verified condition (`verify.Result.summary`)
    verified: NotRequired[bool]
    reason: NotRequired[str]        # why no neural level was certified
    lyapunov: NotRequired[Lyapunov | None]
    growth: NotRequired[Growth | None]
    statement: NotRequired[dict]    # `Statement.to_json`, checked by `Statement.of_json`
    statement_sha256: NotRequired[str]
    request: NotRequired[dict]      # the options it was made with (`pipeline.requested`)
    kernels: NotRequired[dict]      # the CPU kernels in force (`kernels.state`)
    areas: NotRequired[dict[str, Any]]  # shares on a grid (`pipeline.roa_areas`)
    times: NotRequired[dict[str, float]]
    leaves_file: NotRequired[str]
    leaves_sha256: NotRequired[str]
    model_sha256: NotRequired[str]
    evidence: NotRequired[Evidence]
    control: NotRequired[Control]   # with inputs: the feedback (the book's chapter 11)
    partial: NotRequired[bool]      # CERT.partial.json, kept by a `certify` that stopped: what it
    error: NotRequired[str]         # certified before it stopped, and why it stopped
    box: NotRequired[list[list[float]]]  # the box X, in a file of version 1 (no statement)


def fields(schema=Certificate) -> dict:
    """{field: type} of a schema (a TypedDict of this module)."""
    return typing.get_type_hints(schema)


def problems(data, schema=Certificate, where: str = "", closed: bool = False) -> list[str]:
    """What in the JSON value `data` does not follow `schema`, each naming its field
    ("quadratic.eps is missing", "c2 is a string, not a number"), [] where it does; `closed`:
    a field the schema does not declare is one too (what the writer's tests ask)."""
    if not isinstance(data, dict):
        return [f"{where or 'the certificate'} is {_kind(data)}, not an object"]
    out, hints = [], fields(schema)
    out += [f"{where}{k} is missing" for k in sorted(schema.__required_keys__) if k not in data]
    if closed:
        out += [f"{where}{k} is not a field of {schema.__name__}" for k in data if k not in hints]
    for k, v in data.items():
        if k in hints:
            out += _conforms(v, hints[k], f"{where}{k}", closed)
    return out


def _conforms(v, t, where: str, closed: bool) -> list[str]:
    """Whether the JSON value v is of type t (module docstring): [] or the problems."""
    origin, args = typing.get_origin(t), typing.get_args(t)
    if t is Any:
        return []
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return []
        ts = [a for a in args if a is not type(None)]
        tried = [_conforms(v, a, where, closed) for a in ts]
        return [] if any(not p for p in tried) else tried[0]
    if isinstance(t, type) and issubclass(t, dict) and hasattr(t, "__required_keys__"):
        return problems(v, t, where + ".", closed)
    if t is float:
        ok = type(v) in (int, float)
        return [] if ok else [f"{where} is {_kind(v)}, not a number"]
    if t in (int, bool, str):
        ok = type(v) is t
        return [] if ok else [f"{where} is {_kind(v)}, not {_NAMES[t]}"]
    if t is dict or origin is dict:
        if not isinstance(v, dict):
            return [f"{where} is {_kind(v)}, not an object"]
        if args and args[1] is not Any:
            return [p for k, x in v.items() for p in _conforms(x, args[1], f"{where}.{k}", closed)]
        return []
    if t is list or origin is list:
        if not isinstance(v, list):
            return [f"{where} is {_kind(v)}, not a list"]
        if args:
            return [p for i, x in enumerate(v) for p in _conforms(x, args[0], f"{where}[{i}]", closed)][:1]
        return []
    raise TypeError(f"the schema's type {t!r} of {where} is not one of JSON's")


_NAMES = {int: "an integer", bool: "true or false", str: "a string"}


def _kind(v) -> str:
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string", list: "a list",
            dict: "an object", type(None): "null"}.get(type(v), type(v).__name__)
