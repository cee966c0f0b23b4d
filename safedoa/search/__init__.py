"""Stage 5 (after the checker, stage 4), the searches: branch and bound over boxes, a
condition verified or a level found directly (`verify`), the same on Dask workers
(`distributed`), and the cluster they run on (`cluster`)."""
