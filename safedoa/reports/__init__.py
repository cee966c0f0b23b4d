"""Stage 9, what the book shows: tables (`report`) beside the paper's numbers (`paper`),
figures (`plots`), shares by Monte Carlo (`montecarlo`), sweeps (`sweep`) and the cache the
chapters compute through (`cache`)."""
