"""The code keeps its own rules: ruff's checks (pyproject.toml) pass, and no private name
crosses a module of the package."""
import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_passes():
    out = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "safedoa", "tests", "benchmarks",
                          "tools"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def private_crossings(root: Path) -> list[str]:
    """`from .m import _name` and `m._name` for a module `m` of the package, anywhere in it."""
    bad = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text())
        modules = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.level > 0 or (node.module or "").startswith("safedoa")):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        bad.append(f"{path.relative_to(root.parent)}:{node.lineno}: imports {a.name}")
                    modules.add(a.asname or a.name)
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                    and isinstance(node.value, ast.Name) and node.value.id in modules):
                bad.append(f"{path.relative_to(root.parent)}:{node.lineno}: {node.value.id}.{node.attr}")
    return bad


def test_no_private_name_crosses_a_module(tmp_path):
    assert private_crossings(ROOT / "safedoa") == []
    pkg = tmp_path / "safedoa"
    pkg.mkdir()
    (pkg / "a.py").write_text("from .b import _hidden\nfrom . import c\nc._other()\n")
    assert [b.split(": ")[1] for b in private_crossings(pkg)] == ["imports _hidden", "c._other"]
