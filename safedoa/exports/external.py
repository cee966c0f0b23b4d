"""The exported files (`safedoa.exports.export`) run through the external verifiers' command lines:
alpha-beta-CROWN (`abcrown.py`) and dReal (`dreal`), where they are installed.

Neither is on PyPI in a form that installs here: alpha-beta-CROWN is a clone of its
repository (point `ABCROWN` at its `complete_verifier/abcrown.py`), dReal a binary on the
PATH. `available(tool)` says whether one is there, and why not; `run(tool, file, time_s)`
runs it on one exported property and reads its verdict: "verified" (unsat / safe),
"falsified" (sat / unsafe: re-check the point with `safedoa verify`), or "unknown"
(timeout, delta-sat, or an answer it did not recognise, with the output's tail).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

TOOLS = ("alpha-beta-CROWN", "dReal")


def _abcrown() -> Path | None:
    path = os.environ.get("ABCROWN")
    return Path(path) if path and Path(path).is_file() else None


def available(tool: str) -> tuple[bool, str]:
    """(True, where it is) or (False, why it cannot run here)."""
    if tool == "alpha-beta-CROWN":
        p = _abcrown()
        if p is not None:
            return True, str(p)
        return False, ("alpha-beta-CROWN not found: set ABCROWN to its complete_verifier/abcrown.py "
                       "(it is a clone of its repository, not a package on PyPI)")
    if tool == "dReal":
        p = shutil.which("dreal")
        return (True, p) if p else (False, "the dreal command is not on the PATH")
    raise ValueError(f"unknown tool {tool!r}; known: {', '.join(TOOLS)}")


def verdict(tool: str, output: str) -> str:
    """The verdict of a tool's output: verified, falsified or unknown."""
    if tool == "alpha-beta-CROWN":
        m = re.findall(r"Result:\s*([A-Za-z-]+)", output)
        last = m[-1].lower() if m else ""
        return {"safe": "verified", "unsat": "verified", "unsafe": "falsified", "sat": "falsified"}.get(last, "unknown")
    first = next((ln.strip() for ln in output.splitlines() if ln.strip()), "")
    return {"unsat": "verified"}.get(first, "unknown")  # delta-sat: a box to re-check, not a point


def run(tool: str, file, time_s: float = 600.0, delta: float = 1e-4) -> dict:
    """Run `tool` on one exported property: an `abcrown_NAME.yaml` for alpha-beta-CROWN, a
    `NAME.smt2` for dReal. Returns {"status", "seconds", "tail"}; a tool that runs past
    `time_s` is stopped, and reported as "unknown" with that reason."""
    ok, where = available(tool)
    if not ok:
        raise RuntimeError(where)
    file = Path(file).resolve()
    if tool == "alpha-beta-CROWN":
        cmd = [sys.executable, where, "--config", str(file)]
        cwd = Path(where).parent
    else:
        cmd = [where, "--precision", repr(delta), "--model", str(file)]
        cwd = file.parent
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=time_s)
        out, status = p.stdout + p.stderr, None
    except subprocess.TimeoutExpired as exc:
        out, status = (exc.stdout or b"").decode(errors="replace") if isinstance(exc.stdout, bytes) else (exc.stdout or ""), "unknown"
        out += f"\nstopped at the time limit ({time_s:g} s)"
    return {"status": status or verdict(tool, out), "seconds": time.perf_counter() - t0, "tail": out[-2000:]}
