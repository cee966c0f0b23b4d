"""Papermill sweeps on a Dask local cluster: every combination run and recorded, failures
recorded while the others complete, finished runs skipped on a rerun."""
import json
from pathlib import Path

import pandas as pd
from command import run  # safedoa ARGS in this process (tests/command.py)

from safedoa.reports.sweep import RESULT, plan, split_values

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "01-safe-doa.md"  # small: the safe DOA on a coarse grid


def sweep(*args):
    return run("sweep", NOTEBOOK, *args, "--workers", "2")


def test_values_parse_as_literals_and_unknown_parameters_are_refused_before_anything_runs(tmp_path):
    assert split_values("1,2.5,[30,30],none,abc") == [1, 2.5, [30, 30], None, "abc"]
    assert len(plan(NOTEBOOK, {"grid": [41, 61], "samples": [10, 20, 30]})) == 6
    r = sweep("-p", "gird", "41,61", "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "has no parameter gird" in r.stderr and "grid" in r.stderr
    assert not (tmp_path / "out").exists()


def test_a_two_worker_sweep_records_every_run_and_failure_and_a_rerun_retries_only_the_failed(tmp_path):
    """Two runs on a 2-worker local cluster, one of them failing (a bad parameter value): both
    recorded, the failure with its error while the other completes; the same command again
    skips the finished run and retries the failed one."""
    out = tmp_path / "sweep"
    args = ("-p", "system", "van_der_pol,no_such_system", "-p", "grid", "41", "-p", "samples", "50",
            "-p", "neighbourhoods", "3", "--out", str(out))
    r = sweep(*args)
    assert r.returncode == 1
    df = pd.read_csv(out / "runs.csv")
    assert list(df.system) == ["van_der_pol", "no_such_system"] and list(df.grid) == [41, 41]
    assert list(df.status) == ["ok", "failed"] and "no_such_system" in df.error[1]
    assert (out / "runs.png").is_file() and "<table" in (out / "runs.html").read_text()
    results = {json.loads(p.read_text())["status"]: p for p in out.glob(f"*/{RESULT}")}
    assert set(results) == {"ok", "failed"}
    assert (results["ok"].parent / "01-safe-doa.ipynb").is_file()
    failed = results["failed"].parent
    assert (failed / "01-safe-doa.failed.ipynb").is_file() and not (failed / "01-safe-doa.ipynb").exists()
    stamps = {k: p.stat().st_mtime_ns for k, p in results.items()}
    again = sweep(*args)
    assert again.returncode == 1
    assert results["ok"].stat().st_mtime_ns == stamps["ok"]  # finished: skipped
    assert results["failed"].stat().st_mtime_ns != stamps["failed"]  # failed: run again
    assert pd.read_csv(out / "runs.csv")[["system", "grid", "status"]].equals(df[["system", "grid", "status"]])


def test_certificate_files_are_paired_with_their_paper_form_in_either_profile(tmp_path):
    from safedoa.check import FORMAT
    from safedoa.reports.report import certificates

    for profile in ("quick", "paper"):
        d = tmp_path / profile
        d.mkdir()
        cert = {"format": FORMAT, "system": "vdp"}
        (d / f"vdp-{profile}.json").write_text(json.dumps(cert | {"form": "shell"}))
        (d / f"vdp-{profile}-paper.json").write_text(json.dumps(cert | {"form": "paper"}))
        (d / f"vdp-{profile}-grown.json").write_text(json.dumps(cert | {"form": "shell"}))
        (d / f"table-i-vdp-{profile}.json").write_text(json.dumps({"key": {}, "value": {}}))  # not a certificate
        (ours, paper), = certificates(d, profile)
        assert ours["form"] == "shell" and paper["form"] == "paper"
