"""Stage 0, what every stage uses: the pinned CPU kernels (`kernels`), torch's threads
(`threads`), the engine's rounding bounds (`rounding`), the default counts (`defaults`) and
files written atomically and cached (`fileio`). Nothing here imports another stage."""
