"""README.md is the door: short, its example runs as written, and what it links to exists."""
import re
import shlex
from pathlib import Path

from command import run

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def blocks(language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", README, re.S | re.M)


def test_the_readme_is_a_door_and_what_it_names_exists():
    assert len(README.splitlines()) <= 80
    assert blocks("bash")[0].split("\n")[:2] == [
        "make book   # creates the pinned environment in .venv, executes the notebooks, renders the HTML",
        "make test   # the same environment, then the unit tests, nbval on the notebooks, the pages"]
    for path in re.findall(r"`([\w./-]+/)`", README) + ["constraints.txt", "LICENSE", "CITATION.cff"]:
        assert (ROOT / path).exists(), path
    links = README.split("## Where to read more")[1]
    assert all(f"({n})" in links for n in (9, 10, 11, 14, 15, 16, 17, 18))  # beyond the paper, the guide, methods

def test_the_readme_example_runs_as_written(tmp_path, monkeypatch):
    """The system file and the three commands, run in a folder of their own; certify is given
    a network trained with small settings (`--model`), so that it takes seconds, not the
    minutes of the quick profile's training."""
    (tmp_path / "my_system.py").write_text(blocks("python")[0])
    monkeypatch.chdir(tmp_path)
    out = run("train", "my_system.py:mine", "--out", "m.npz", "--set", "collocation=20000", "--set", "epochs=8",
              "--set", "data=500", "--set", "guided_rounds=0")
    assert out.returncode == 0, out.stderr
    commands = [shlex.split(line.split("#")[0]) for line in blocks("bash")[1].strip().splitlines()]
    assert [c[0] for c in commands] == [".venv/bin/safedoa"] * 3
    outputs = []
    for c in commands:
        args = c[1:] + (["--model", "m.npz", "--cells", "40000"] if c[1] == "certify" else [])
        outputs.append(run(*args))
        assert outputs[-1].returncode == 0, (c, outputs[-1].stderr)
    assert "VERIFIED" in outputs[0].stdout and "VALID" in outputs[1].stdout
    assert (tmp_path / "mine.json").is_file() and (tmp_path / "mine.png").stat().st_size > 10000
