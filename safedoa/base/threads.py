"""How many threads torch uses: one per core that is free when the work starts.

torch's default is one intra-op thread per core. When another process holds a core, the
threads of every parallel operation wait for the one that is descheduled: on a 2-core
machine the level search then runs 3x slower beside one busy core, where losing half the
machine should cost at most 2x (benchmarks/contention.py measures it). `free_cores` reads
how busy this process's cores were over a short interval (/proc/stat, on Linux), and
`threads("auto")` uses that many threads, at least one. One thread on an idle machine would
cost about 10-20%, so an idle machine keeps them all.

The command line applies `use(args.threads)` once at its start (`--threads N`, or the
`SAFEDOA_THREADS` environment variable; "auto" by default). Library users call `use` where
they want it; nothing changes torch's setting on import.
"""
from __future__ import annotations

import os
import time

ENV = "SAFEDOA_THREADS"


def cores() -> list[int]:
    """The cores this process may run on."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return list(range(os.cpu_count() or 1))


def _jiffies() -> dict:
    """{core: (idle, total)} from /proc/stat."""
    out = {}
    with open("/proc/stat") as fh:
        for line in fh:
            name, *vals = line.split()
            if name.startswith("cpu") and name != "cpu":
                v = [int(x) for x in vals[:8]]  # user nice system idle iowait irq softirq steal
                out[int(name[3:])] = (v[3] + v[4], sum(v))
    return out


def free_cores(sample_s: float = 0.1) -> float:
    """How many of this process's cores were idle over `sample_s` seconds (a fraction per
    core, summed). Where /proc/stat cannot be read, every core counts as free."""
    mine = cores()
    try:
        a = _jiffies()
        time.sleep(sample_s)
        b = _jiffies()
    except OSError:
        return float(len(mine))
    free = 0.0
    for c in mine:
        if c in a and c in b and b[c][1] > a[c][1]:
            free += (b[c][0] - a[c][0]) / (b[c][1] - a[c][1])
        else:
            free += 1.0
    return free


def threads(setting: int | str | None = None, measure: bool = True) -> int:
    """The thread count for `setting`: an int (at least 1); "auto" (one per core free now,
    at least one; with `measure` False, one per core, without sampling the load); None reads
    `SAFEDOA_THREADS` (default "auto")."""
    if setting is None:
        setting = os.environ.get(ENV, "auto")
    if isinstance(setting, str) and setting.strip().lower() == "auto":
        return max(1, min(len(cores()), int(free_cores() + 0.5))) if measure else len(cores())
    try:
        n = int(setting)
    except (TypeError, ValueError):
        raise ValueError(f"threads must be a positive integer or 'auto', got {setting!r}") from None
    if n < 1:
        raise ValueError(f"threads must be a positive integer or 'auto', got {setting!r}")
    return n


def use(setting: int | str | None = None) -> int:
    """Set torch's intra-op threads from `setting` (see `threads`); returns the count."""
    import torch

    n = threads(setting)
    torch.set_num_threads(n)
    return n
