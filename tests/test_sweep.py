"""Papermill sweeps on a Dask local cluster: every combination run and recorded, failures
recorded while the others complete, finished runs skipped on a rerun."""
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from safedoa.sweep import RESULT, plan, split_values

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "01-safe-doa.md"  # small: the safe DOA on a coarse grid


def sweep(*args):
    return subprocess.run([sys.executable, "-m", "safedoa", "sweep", str(NOTEBOOK), *args, "--workers", "2"],
                          capture_output=True, text=True)


def test_values_parse_as_literals_and_unknown_parameters_are_refused_before_anything_runs(tmp_path):
    assert split_values("1,2.5,[30,30],none,abc") == [1, 2.5, [30, 30], None, "abc"]
    assert len(plan(NOTEBOOK, {"grid": [41, 61], "samples": [10, 20, 30]})) == 6
    r = sweep("-p", "gird", "41,61", "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "has no parameter gird" in r.stderr and "grid" in r.stderr
    assert not (tmp_path / "out").exists()


def test_a_two_worker_sweep_records_every_run_and_a_rerun_skips_them(tmp_path):
    out = tmp_path / "sweep"
    r = sweep("-p", "grid", "41,61", "-p", "samples", "50", "--out", str(out))
    assert r.returncode == 0, r.stderr
    df = pd.read_csv(out / "runs.csv")
    assert list(df.grid) == [41, 61] and set(df.status) == {"ok"} and (out / "runs.png").is_file()
    assert "<table" in (out / "runs.html").read_text()
    results = sorted(out.glob(f"*/{RESULT}"))
    assert len(results) == 2 and all((p.parent / "01-safe-doa.ipynb").is_file() for p in results)
    stamps = [p.stat().st_mtime_ns for p in results]
    again = sweep("-p", "grid", "41,61", "-p", "samples", "50", "--out", str(out))
    assert again.returncode == 0 and [p.stat().st_mtime_ns for p in results] == stamps  # both skipped
    assert pd.read_csv(out / "runs.csv").equals(df)


def test_a_failing_run_is_recorded_while_the_others_complete(tmp_path):
    out = tmp_path / "sweep"
    r = sweep("-p", "system", "van_der_pol,no_such_system", "-p", "grid", "41", "-p", "samples", "50",
              "--out", str(out))
    assert r.returncode == 1
    df = pd.read_csv(out / "runs.csv").set_index("system")
    assert df.loc["van_der_pol", "status"] == "ok" and df.loc["no_such_system", "status"] == "failed"
    assert "no_such_system" in df.loc["no_such_system", "error"]
    failed = next(p for p in out.glob(f"*/{RESULT}") if json.loads(p.read_text())["status"] == "failed")
    assert (failed.parent / "01-safe-doa.failed.ipynb").is_file() and not (failed.parent / "01-safe-doa.ipynb").exists()


def test_certificate_files_are_paired_with_their_paper_form_in_either_profile(tmp_path):
    from safedoa.report import certificates

    for profile in ("quick", "paper"):
        d = tmp_path / profile
        d.mkdir()
        cert = {"format": "safedoa-certificate/1", "system": "vdp"}
        (d / f"vdp-{profile}.json").write_text(json.dumps(cert | {"form": "shell"}))
        (d / f"vdp-{profile}-paper.json").write_text(json.dumps(cert | {"form": "paper"}))
        (d / f"vdp-{profile}-grown.json").write_text(json.dumps(cert | {"form": "shell"}))
        (d / f"table-i-vdp-{profile}.json").write_text(json.dumps({"key": {}, "value": {}}))  # not a certificate
        (ours, paper), = certificates(d, profile)
        assert ours["form"] == "shell" and paper["form"] == "paper"
