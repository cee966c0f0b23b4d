"""Wall time of whole `safedoa` processes, where start-up counts: `--help`, `systems`, `check`
of chapter 6's quick certificate, and `verify --condition s` at its levels, each run `--runs`
times (min / median / max, seconds), with the third-party packages each imports (read from
`python -X importtime`) and, for `check` and `verify`, the times they report with --json
(start-up, and the search or the checking on its own: what a notebook, which pays no
start-up, would spend).

    .venv/bin/python benchmarks/startup.py [--certificate book/artifacts/van_der_pol-quick.json]

The certificate is the one the book's chapter 6 keeps (`make book` writes it); without it the
benchmark certifies Van der Pol with the defaults first (a couple of minutes).
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAFEDOA = [sys.executable, "-m", "safedoa"]


# `python -m safedoa ARGS`, printing at exit the third-party packages it has imported
HOOK = """import atexit, sys
def _report():
    files = {m.split(".")[0]: getattr(v, "__file__", None) or "" for m, v in list(sys.modules.items())}
    print("IMPORTED", *sorted(m for m, f in files.items() if "site-packages" in f and m[0] != "_"), file=sys.stderr)
atexit.register(_report)
import runpy
sys.argv = ["safedoa", *sys.argv[1:]]
runpy.run_module("safedoa", run_name="__main__")
"""


def imported(args: list) -> list:
    """The top-level packages from site-packages that `safedoa ARGS` has imported when it exits."""
    r = subprocess.run([sys.executable, "-c", HOOK, *args], capture_output=True, text=True, cwd=ROOT)
    lines = [line for line in r.stderr.splitlines() if line.startswith("IMPORTED")]
    return lines[-1].split()[1:] if lines else ["(no report: " + r.stderr.strip()[-200:] + ")"]


def timed(args: list, runs: int) -> tuple:
    """(wall seconds of each run, each run's stdout)."""
    import time

    walls, outs = [], []
    for _ in range(runs):
        t = time.perf_counter()
        r = subprocess.run([*SAFEDOA, *args], capture_output=True, text=True, cwd=ROOT)
        walls.append(time.perf_counter() - t)
        if r.returncode != 0:
            raise SystemExit(f"safedoa {' '.join(map(str, args))} failed ({r.returncode}): {r.stderr.strip()}")
        outs.append(r.stdout)
    return walls, outs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--certificate", default=str(ROOT / "book/artifacts/van_der_pol-quick.json"))
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args(argv)
    cert = Path(args.certificate)
    if not cert.is_file():
        cert = Path(tempfile.mkdtemp()) / "van_der_pol.json"
        print(f"{args.certificate} not found: certifying van_der_pol into {cert}", flush=True)
        subprocess.run([*SAFEDOA, "certify", "van_der_pol", "--out", str(cert)], check=True, cwd=ROOT)
    c = json.loads(cert.read_text())
    levels = ["--c2", repr(c["c2"]), "--w2", repr(c["w2"]), "--eps", repr(c["eps"])]
    commands = {"--help": ["--help"], "systems": ["systems"], "check": ["check", str(cert), "--json"],
                "verify --condition s": ["verify", "van_der_pol", "--weights", str(cert.with_name(c["model_file"])),
                                         *levels, "--condition", "s", "--json"]}
    print(f"{'command':22s} {'min s':>6s} {'median':>7s} {'max s':>6s}  reported (median): imports")
    for name, a in commands.items():
        walls, outs = timed(a, args.runs)
        reported = ""
        if a[-1] == "--json":
            times = [json.loads(out)["times"] for out in outs]
            keys = ("startup_s", "verify_s") if name.startswith("verify") else ("startup_s", "total_s")
            reported = ", ".join(f"{k} {statistics.median(t[k] for t in times):.2f}" for k in keys) + "; "
        print(f"{name:22s} {min(walls):6.2f} {statistics.median(walls):7.2f} {max(walls):6.2f}  "
              f"{reported}{', '.join(imported(a)) or 'none'}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
