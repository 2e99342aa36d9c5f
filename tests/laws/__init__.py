"""Laws and units: each law against its math, the plant's dynamics, the scenario loader,
link models (no processes)."""
