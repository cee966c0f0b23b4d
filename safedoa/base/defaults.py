"""The counts that bound the work by default, per dimension: plain numbers, importable without
the engine (the command line's help and argument checks read them before anything runs).

`safedoa.search.verify.Budget` and `safedoa.certificates.grow.Growth` take their defaults from here.
"""

BOXES = 50_000_000  # boxes of one search (`Budget().boxes`): a fixed-level proof, the quadratic certificate

# Per dimension, boxes per level search and the stall window (boxes). In up to 3 dimensions
# the searches end at their tolerance well inside the box count (the book's numbers). In 4-D a
# box of the neural conditions costs ~4 ms on 2 cores and the lower bound of (s) creeps
# (power_4d, quick network: 0.2994 after 9.5 min and 50 million boxes asked for); 20000
# boxes, what chapter 8 has always used, take about 25 s, and the stall rule stops a search
# sooner where 5000 boxes raise its lower bound by less than 0.1%.
DEFAULT_BOXES = {1: BOXES, 2: BOXES, 3: BOXES, 4: 20_000}
DEFAULT_STALL = {4: 5_000}

# Per dimension, boxes of the quadratic certificate's level search. In 4-D 300000 boxes stop it
# short of its optimum (power_4d: c2 = 133.55 where 50 million boxes reach 140.64), and the
# growth certifies the same share from either core (82.05% +- 0.48% of the safe DOA, 50000
# Monte Carlo points) with 168208 leaves to keep and re-prove instead of 6062280: on 2 cores,
# --no-lyapunov, certify took 238 s against 272 s (1.4 against 2.1 GiB) and check 105 s against
# 209 s (0.3 against 1.1 GiB).
QUAD_BOXES = {1: BOXES, 2: BOXES, 3: BOXES, 4: 300_000}

# Default grid cells of the growth, and times the border cells that did not join are split in
# 2^n children (`grow.default_split`), by dimension. In 4-D, 20^4 split once: power_4d from its
# quadratic core alone (quick network, c2 = 133.6, 20000 Monte Carlo points) grows 42328 cells
# of 20^4 (55%) and 330592 children (81.7% of its safe DOA in all) in 357 s of growth on
# 2 cores, where 24^4 cells unsplit grew 66% in 213 s and 16^4 split once 10.6% (cells of 16^4
# are too coarse for the affine enclosures to land in).
CELLS = {1: 400_000, 2: 400_000, 3: 400_000, 4: 160_000}
SPLIT = {1: 2, 2: 2, 3: 2, 4: 1}


def by_dimension(table: dict, n: int, default=None):
    """The entry of `table` for an n-dimensional system (the largest dimension it lists for
    n above them; `default` where it lists none)."""
    return table.get(min(n, max(table)), default)
