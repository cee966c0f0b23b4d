"""Where distributed work runs: a Dask cluster and how tasks go to it (no torch here).

`Cluster.start()` is a local `distributed.LocalCluster` of single-threaded worker
processes by default (2, at most the cores), or the user's own cluster given its
scheduler's address. `Cluster.map` runs a task on a list of argument tuples, in order, with
a progress bar; a task that uses torch runs with the cluster's `threads` torch threads.
The level searches (`safedoa.search.distributed`), the growth's bounding stage (`safedoa.certificates.grow`)
and the checker's re-proofs (`safedoa.check`) send their work through it.
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field

from tqdm import tqdm


@dataclass
class Cluster:
    """A Dask client and how to use it: the root box is cut into `pieces` pieces, and each
    task runs torch with `threads` threads (workers times threads at most the cores)."""

    client: object
    pieces: int = 16
    threads: int = 1
    owned: bool = field(default=False, repr=False)  # a local cluster we started: closed by close()
    environ: dict | None = field(default=None, repr=False)  # this process's environment before it

    @classmethod
    def start(cls, workers: int | None = None, scheduler: str | None = None, pieces: int = 16) -> "Cluster":
        """The cluster at `scheduler`, or a local one of `workers` single-threaded worker
        processes (default: 2, at most the cores), each task using its share of the cores."""
        import dask
        from distributed import Client, LocalCluster

        from ..base.threads import cores

        if pieces < 1:
            raise ValueError(f"pieces must be positive, got {pieces}")
        if scheduler:
            client = Client(scheduler)
            info = client.scheduler_info()["workers"]
            per = min((w.get("nthreads", 1) for w in info.values()), default=1)
            return cls(client, pieces, max(1, per))
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be positive, got {workers}")
        n = workers or min(2, len(cores()))
        saved = dict(os.environ)  # a LocalCluster sets OMP_NUM_THREADS=1 (and more) in this process
        try:
            # Dask's nannies set MALLOC_TRIM_THRESHOLD_=65536 in their workers (and so in the
            # kernels a worker starts): glibc then hands memory back at every large free, and
            # the allocation-heavy torch work here ran 3.4x slower (the growth of 50000 cells
            # of Van der Pol: 17.4 s, 9.3 s of it in the kernel, against 5.1 s). Unset it.
            with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
                local = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
        finally:
            _restore(saved)
        return cls(Client(local), pieces, max(1, len(cores()) // n), owned=True, environ=saved)

    def verify(self, cond, budget, **options):
        """`verify.verify` over the pieces of the root box (`safedoa.search.distributed.verify`)."""
        from .distributed import verify

        return verify(cond, budget, **options)

    def level_search(self, cond, fn: str, cap: float, budget, **options):
        """`verify.level_search` over the pieces of the root box
        (`safedoa.search.distributed.level_search`)."""
        from .distributed import level_search

        return level_search(cond, fn, cap, budget, **options)

    @property
    def workers(self) -> int:
        """The tasks the cluster runs at once (its workers' threads)."""
        return sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values())

    def map(self, task, items: list, desc: str = "", progress: bool = False, sizes=None, unit: str = "part",
            tick=None, window: int | None = None) -> list:
        """[task(*item) for item in items], each on a worker with `threads` torch threads; in
        the order of `items`. A bar counts the items done, or their `sizes` in `unit`s; with
        `tick`, tick(size) is told instead as each one finishes. With a `window`, at most that
        many items are submitted at a time (their arguments held by the scheduler until a
        worker takes them: memory), else all at once."""
        from distributed import as_completed

        sizes = sizes or [1] * len(items)
        out, pending, todo = [None] * len(items), {}, iter(range(len(items)))

        def submit():
            i = next(todo, None)
            if i is not None:
                f = self.client.submit(_threaded, task, self.threads, *items[i], pure=False)
                pending[f.key] = i
                return f

        first = [submit() for _ in range(min(window or len(items), len(items)))]
        running = as_completed([f for f in first if f is not None])
        with tqdm(total=sum(sizes), desc=desc, unit=unit, disable=not progress or tick is not None) as bar:
            for f in running:
                i = pending.pop(f.key)
                out[i] = f.result()
                (tick or bar.update)(sizes[i])
                nxt = submit()
                if nxt is not None:
                    running.add(nxt)
        return out

    def scatter(self, value):
        """`value` sent once to every worker: a task given the returned future receives the
        worker's copy (deserialised once per worker, not once per task)."""
        return self.client.scatter(value, broadcast=True)

    def close(self):
        cluster = getattr(self.client, "cluster", None)
        self.client.close()
        if self.owned and cluster is not None:
            cluster.close()
        if self.environ is not None:  # as it was before the cluster (a restarted worker sets it again)
            _restore(self.environ)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _restore(environ: dict):
    for k in set(os.environ) - set(environ):
        del os.environ[k]
    os.environ.update(environ)


def _threaded(task, threads: int, *args):
    torch = sys.modules.get("torch")  # imported with the task's module where it uses torch
    if torch is not None:
        torch.set_num_threads(threads)
    return task(*args)
