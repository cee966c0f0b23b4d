"""The command line, as a user runs it."""
import json
import subprocess
import sys

import pytest
from command import run  # safedoa ARGS in this process (tests/command.py)


def test_systems_lists_the_paper_systems():
    out = subprocess.run([sys.executable, "-m", "safedoa", "systems"], capture_output=True, text=True)  # the entry point
    assert out.returncode == 0
    for name in ("van_der_pol", "two_machine", "power_4d"):
        assert name in out.stdout


def test_doa_json(user_system_file):
    out = run("doa", "van_der_pol", "--grid", "101", "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["grid"] == 101 and 9.9 < result["area"] < 10.4
    assert abs(result["fraction"] - result["area"] / 35.0) < 1e-12
    out = run("doa", f"{user_system_file}:mine", "--grid", "51", "--json")
    assert out.returncode == 0, out.stderr
    assert 0 < json.loads(out.stdout)["fraction"] <= 1


def test_doa_errors_are_clear():
    out = run("doa", "nonexistent", "--grid", "11")
    assert out.returncode == 2 and "unknown system 'nonexistent'" in out.stderr
    out = run("doa", "power_4d", "--grid", "1000")
    assert out.returncode == 2 and "more than" in out.stderr


def test_quadratic_json_and_user_system(user_system_file):
    out = run("quadratic", "van_der_pol", "--json")
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert {"P", "c1", "c2_max", "c2", "eps", "time_s"} <= set(r)
    assert r["status"] == "verified" and 11.0846 <= r["c2"] <= 11.1403
    out = run("quadratic", f"{user_system_file}:mine", "--json", "--method", "bisection")
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["status"] == "verified" and r["c1"] < r["c2"] <= r["c2_max"]


def test_quadratic_bad_method():
    out = run("quadratic", "van_der_pol", "--method", "newton")
    assert out.returncode == 2 and "invalid choice: 'newton'" in out.stderr


def test_threads_follow_the_free_cores_and_bad_counts_are_refused():
    import subprocess as sp
    import sys as _sys
    import time as _time

    from safedoa.base.threads import cores, free_cores, threads

    assert threads(3) == 3 and 1 <= threads("auto") <= len(cores())
    for bad in (0, -1, "two"):
        with pytest.raises(ValueError, match="threads must be a positive integer or 'auto'"):
            threads(bad)
    hog = sp.Popen([_sys.executable, "-c", "while True: pass"])
    try:
        _time.sleep(0.3)
        assert free_cores(0.2) < len(cores()) - 0.5  # the busy core is not counted as free
    finally:
        hog.kill()
        hog.wait()
    r = run("--threads", "0", "systems")
    assert r.returncode == 2 and "threads must be a positive integer" in r.stderr
