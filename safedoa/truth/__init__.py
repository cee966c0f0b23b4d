"""Stage 2, the ground truth: the value functions V and W and the true safe DOA on a grid
(`values`, Sections V to VII), the outer estimate of a robust safe DOA (`robust`) and the
reference estimate of a safe null-controllability region (`control`)."""
