"""`safedoa ARGS` as the tests run it: `safedoa.cli.main`, the function behind `python -m
safedoa`, called in this process with its output captured. A new interpreter would spend
about 3 s importing torch and sympy before each command that uses them; `test_cli.py` and
`test_startup.py` still run the entry point itself. torch's thread count, which a command sets (`--threads`), is restored
after it."""
import contextlib
import io
import subprocess

import torch

from safedoa.cli import main


def run(*args) -> subprocess.CompletedProcess:
    """Run `safedoa ARGS`; its exit code (argparse's 2 for a bad argument included), stdout and
    stderr, as `subprocess.run(..., capture_output=True, text=True)` would give them."""
    out, err, threads = io.StringIO(), io.StringIO(), torch.get_num_threads()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exc:  # argparse: --help, or a bad argument
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        torch.set_num_threads(threads)
    return subprocess.CompletedProcess(["safedoa", *map(str, args)], code, out.getvalue(), err.getvalue())
