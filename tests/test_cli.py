"""The command line, as a user runs it."""
import json
import subprocess
import sys


def run(*args):
    return subprocess.run([sys.executable, "-m", "safedoa", *args], capture_output=True, text=True)


def test_systems_lists_the_paper_systems():
    out = run("systems")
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
