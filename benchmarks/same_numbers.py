"""Benchmark: the numbers two versions of the library must print alike (a refactor keeps them).

Chapters 6's and 7's quick certificates, made as the chapters make them (`Cache.model`, then
`Cache.certificate` with a grid of 201 points and 200000 cells of growth) under the library
on PYTHONPATH, printed as JSON: the sha256 of the network's weights, c1, c2, w2, the grown
cells, the areas, the evidence and check's verdict. Run it under each tree into folders of
its own, and compare the two outputs:

    PYTHONPATH=/path/to/old python benchmarks/same_numbers.py /tmp/old > old.json
    PYTHONPATH=. python benchmarks/same_numbers.py /tmp/new > new.json
    diff old.json new.json
"""
from __future__ import annotations

import hashlib
import json
import sys

import numpy as np


def main(argv=None):
    import safedoa

    out = (argv or sys.argv[1:] or ["benchmarks/out/same_numbers"])[0]
    cache, res = safedoa.Cache(out, "quick"), {}
    for name in ("van_der_pol", "two_machine"):
        system = safedoa.load_system(name)
        mlp, model = cache.model(system)
        with np.load(model) as z:
            weights = b"".join(np.ascontiguousarray(z[k]).tobytes() for k in sorted(z.files)
                               if k[0] in "Wb" and k[1:].isdigit())
        cert, path = cache.certificate(system, mlp, model, grid=201, grow=safedoa.Growth(cells=200_000))
        res[name] = {"weights": hashlib.sha256(weights).hexdigest()[:16], "c1": cert["c1"], "c2": cert["c2"],
                     "w2": cert["w2"], "verified": cert["verified"], "grown": cert["growth"]["grown_cells"],
                     "areas": cert["areas"], "evidence": cert.get("evidence", {}), "check": cache.check(path)["valid"]}
    print(json.dumps(res, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
