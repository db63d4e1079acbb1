"""The seed paper's printed tables as CSV (see montecarlo.paper.reproduce)."""
