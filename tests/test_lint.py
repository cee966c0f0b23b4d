"""The code keeps its own rules: ruff's checks (pyproject.toml) pass, no private name
crosses a module of the package, and imports point down the stages (`safedoa/__init__.py`)."""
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


STAGES = ("base", "problem", "truth", "enclosures", "check", "search", "certificates", "learning", "exports",
          "reports", "cli")  # the package's folders, lowest first


def imports(root: Path) -> dict[str, set[str]]:
    """{module: the package's modules it imports}, dotted from the package (`search.verify`),
    every import counted, those inside functions too; a name imported from a package that
    is a module of it counts as that module."""
    modules = {p.relative_to(root).with_suffix("").as_posix().replace("/", ".").removesuffix(".__init__")
               for p in root.rglob("*.py")}
    out = {}
    for path in sorted(root.rglob("*.py")):
        name = path.relative_to(root).with_suffix("").as_posix().replace("/", ".")
        package = name.split(".")[:-1]
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level > 0:
                base = package[: len(package) - (node.level - 1)] + (node.module.split(".") if node.module else [])
            elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == root.name:
                base = node.module.split(".")[1:]
            elif isinstance(node, ast.Import):
                found |= {".".join(a.name.split(".")[1:]) for a in node.names if a.name.split(".")[0] == root.name}
                continue
            else:
                continue
            for a in node.names:
                child = ".".join([*base, a.name])
                found.add(child if child in modules else ".".join(base))
        out[name.removesuffix(".__init__")] = found - {"", "__init__"}
    return out


def upward(root: Path) -> list[str]:
    """Imports of a module from a later stage than its own, and pairs of modules that import
    each other (the root's `__version__` is the package's, and counts as no stage)."""
    graph, bad = imports(root), []
    top = len(STAGES)  # the package's door (__init__, __main__): above every stage
    stage = {m: STAGES.index(m.split(".")[0]) if m.split(".")[0] in STAGES else top for m in graph}
    for m, deps in graph.items():
        bad += [f"{m} imports {d}, a later stage" for d in sorted(deps) if stage.get(d, -1) > stage[m]]
        bad += [f"{m} and {d} import each other" for d in sorted(deps) if m < d and m in graph.get(d, ())]
    return bad


def test_imports_point_down_the_stages(tmp_path):
    root = ROOT / "safedoa"
    assert sorted(p.name for p in root.iterdir() if p.is_dir() and (p / "__init__.py").exists()) == sorted(STAGES)
    assert upward(root) == []
    pkg = tmp_path / "safedoa"
    for stage in ("base", "search"):
        (pkg / stage).mkdir(parents=True)
        (pkg / stage / "__init__.py").write_text("")
    (pkg / "base" / "a.py").write_text("def f():\n    from ..search import b\n")
    (pkg / "search" / "b.py").write_text("from ..base.a import f\n")
    assert upward(pkg) == ["base.a imports search.b, a later stage", "base.a and search.b import each other"]
