"""The certificate's schema (safedoa/problem/schema.py) is the one the pipeline writes and every
reader reads: each field a reader of the package names is declared, the validator refuses
a field of the wrong type naming it, and the checker refuses such a file in one line."""
import ast
import json
import shutil
import types
import typing
from pathlib import Path

import pytest

from safedoa.check import NotACertificate, read_certificate
from safedoa.problem import schema

ROOT = Path(__file__).resolve().parents[1]
HOLDERS = {"cert", "kept"}  # the names a certificate's JSON goes by in the package (and `x.cert`, `x.data`)


def _path(node):
    """The keys of a chain cert["a"]["b"] or cert.get("a").get("b") on a certificate, or None."""
    if isinstance(node, ast.Name):
        return () if node.id in HOLDERS else None
    if isinstance(node, ast.Attribute):
        return () if node.attr in ("cert", "data") else None
    if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, str):
        head = _path(node.value)
        return None if head is None else (*head, node.slice.value)
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get"
            and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
        head = _path(node.func.value)
        return None if head is None else (*head, node.args[0].value)
    return None


def declared(keys) -> bool:
    """Whether the schema declares the field at `keys` (below an untyped object, any is)."""
    t = schema.Certificate
    for k in keys:
        if not hasattr(t, "__required_keys__"):
            return True
        hints = schema.fields(t)
        if k not in hints:
            return False
        t = hints[k]
        if typing.get_origin(t) in (typing.Union, types.UnionType):
            t = next(a for a in typing.get_args(t) if a is not type(None))
    return True


def undeclared(root: Path) -> list[str]:
    bad = set()
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            keys = _path(node)
            if keys and not declared(keys):
                bad.add(f"{path.relative_to(root.parent)}:{node.lineno}: {'.'.join(keys)}")
    return sorted(bad)


def test_every_field_a_reader_names_is_declared(tmp_path):
    assert undeclared(ROOT / "safedoa") == []
    (tmp_path / "safedoa").mkdir()
    (tmp_path / "safedoa" / "a.py").write_text('x = cert["growth"]["shape"], cert["w3"], region.cert.get("growth")["cels"]\n')
    assert [b.split(": ")[1] for b in undeclared(tmp_path / "safedoa")] == ["growth.cels", "w3"]


def test_the_validator_names_each_field_of_the_wrong_type():
    good = {"model_file": None, "P": [[1.0]], "c1": 0.1, "c2_quadratic": 1, "quadratic": {"eps": 1e-4, "B_radius": [0.1]},
            "w2": None, "lyapunov": {"level": float("-inf"), "eps": 1e-6}}
    assert schema.problems(good) == []
    assert schema.problems(good | {"c1": "0.1"}) == ["c1 is a string, not a number"]
    assert schema.problems(good | {"verified": 1}) == ["verified is an integer, not true or false"]
    assert schema.problems(good | {"growth": {"shape": [2.5], "lo": [0], "hi": [1], "steps": 1}}) == \
        ["growth.shape[0] is a number, not an integer"]
    assert schema.problems({k: v for k, v in good.items() if k != "quadratic"} | {"P": {}}) == \
        ["quadratic is missing", "P is an object, not a list"]
    assert schema.problems(good | {"w4": 1}) == [] and schema.problems(good | {"w4": 1}, closed=True) == \
        ["w4 is not a field of Certificate"]
    assert schema.problems([1]) == ["the certificate is a list, not an object"]


def test_what_certify_writes_follows_the_schema_and_the_checker_refuses_a_field_of_the_wrong_type(
        vdp_certificates, tmp_path):
    for form, (cert, path) in vdp_certificates.items():
        assert schema.problems(json.loads(path.read_text()), closed=True) == [], form
    cert, path = vdp_certificates["shell"]
    for f in (path, path.with_name(cert["leaves_file"]), path.with_name(cert["model_file"])):
        shutil.copy(f, tmp_path / f.name)
    data = json.loads(path.read_text())
    data["quadratic"]["eps"] = "1e-4"
    (tmp_path / path.name).write_text(json.dumps(data))
    with pytest.raises(NotACertificate, match=r"quadratic\.eps is a string, not a number \(the evidence of the "
                                              r"obligation 'quadratic margin'\)"):
        read_certificate(tmp_path / path.name)
