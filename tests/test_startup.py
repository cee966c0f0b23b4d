"""A command imports what it uses: `--help`, `systems` and argument errors answer without torch
or sympy, `check` without torch; `verify --condition` checks one condition of the form, with
the verdict the whole form gives it."""
import json
import subprocess
import sys
from pathlib import Path

import pytest
from command import run  # safedoa ARGS in this process (tests/command.py)

ROOT = Path(__file__).resolve().parents[1]


def import_chain(args: list, module: str) -> tuple:
    """(the process of `python -X importtime -m safedoa ARGS`, the chain of imports through
    which it first imported `module`, as "module <- importer <- ... <- top", or None).

    -X importtime writes a module after the modules it imports, indented by its depth, so a
    module's importers are the first lines after it at each smaller depth."""
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "safedoa", *map(str, args)],
                       capture_output=True, text=True, cwd=ROOT)
    rows = []
    for line in r.stderr.splitlines():
        if line.startswith("import time:") and line.count("|") == 2:
            field = line.split("|")[2]
            if field.strip() != "imported package":
                rows.append(((len(field) - len(field.lstrip()) - 1) // 2, field.strip()))
    for i, (depth, name) in enumerate(rows):
        if name == module:
            chain = [name]
            for d, importer in rows[i + 1:]:
                if d < depth:
                    chain.append(importer)
                    depth = d
            return r, " <- ".join(chain)
    return r, None


@pytest.mark.parametrize("args", [["--help"], ["systems"], ["certify", "van_der_pol", "--out", "c.json", "--cells", "-5"],
                                  ["verify", "--help"]], ids=["help", "systems", "argument error", "verify help"])
def test_quick_commands_import_neither_torch_nor_sympy(args):
    for module in ("torch", "sympy"):
        r, chain = import_chain(args, module)
        assert r.returncode in (0, 2) and "Traceback" not in r.stderr, r.stderr[-2000:]
        assert chain is None, f"`safedoa {' '.join(args)}` imports {module}: {chain}"
    if args == ["systems"]:
        assert "power_4d     n=4  obstacles=0  dt=0.05" in r.stdout


def test_check_does_not_import_torch(vdp_certificates):
    _, path = vdp_certificates["shell"]
    r, chain = import_chain(["check", path, "--json"], "torch")
    assert r.returncode == 0 and json.loads(r.stdout)["valid"], r.stderr[-2000:]
    assert chain is None, f"`safedoa check` imports torch: {chain}"
    times = json.loads(r.stdout)["times"]
    assert {"startup_s", "read_s", "q_s", "s_s", "cells_s", "total_s"} <= set(times)


def test_the_catalog_lists_each_system_as_it_is_built():
    from safedoa.problem.catalog import CATALOG
    from safedoa.problem.systems import REGISTRY

    assert list(CATALOG) == list(REGISTRY)
    for name, entry in CATALOG.items():
        s = REGISTRY[name]()
        assert (s.name, s.n, len(s.g), s.dt, tuple(map(tuple, s.domain)), s.description) == (
            entry.name, entry.n, entry.obstacles, entry.dt, entry.domain, entry.description)


def verdicts(*args) -> dict:
    out = run("verify", *args, "--json")
    assert out.returncode in (0, 1), out.stderr
    return {k: (r["status"], r["leaves"]) for k, r in json.loads(out.stdout)["conditions"].items()}


def test_one_condition_has_the_verdict_of_the_whole_form(vdp_certificates, tmp_path):
    (paper, paper_path), (shell, _) = vdp_certificates["paper"], vdp_certificates["shell"]
    model = str(paper_path.with_name(paper["model_file"]))
    # a Lyapunov candidate for (L): V_P itself, as a user file
    P = paper["P"]
    (tmp_path / "L.py").write_text("import sympy as sp\nx1, x2 = sp.symbols('x1 x2')\n"
                                   f"L = {P[0][0]!r}*x1**2 + {2 * P[0][1]!r}*x1*x2 + {P[1][1]!r}*x2**2\n")
    candidate = ["--lyapunov", f"{tmp_path / 'L.py'}:L"]
    forms = {"paper": ["--form", "paper", "--c2", repr(paper["c2"]), "--w1", repr(paper["w1"]), "--w2", repr(paper["w2"])],
             "shell": ["--c2", repr(shell["c2"]), "--w2", repr(shell["w2"])]}
    for form, levels in forms.items():
        for level in (0.5 * shell["c2"], 3 * shell["c2"]):  # (L) holds below c2 and fails far above it
            common = ["van_der_pol", "--weights", model, *levels, "--lyapunov-level", repr(level), *candidate]
            whole = verdicts(*common)
            assert set(whole) == ({"s", "L"} if form == "shell" else {"a", "b", "c", "L"})
            assert {k for k, (status, _) in whole.items() if status != "verified"} == (set() if level < shell["c2"] else {"L"})
            for k, verdict in whole.items():
                assert verdicts(*common, "--condition", k) == {k: verdict}
    r = run("verify", "van_der_pol", "--weights", model, *forms["shell"], "--condition", "a")
    assert r.returncode == 2 and r.stderr.strip() == (
        "safedoa verify: error: --condition a: the shell form has (s); (L) needs --lyapunov-level")
