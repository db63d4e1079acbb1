"""ISO 286 tables as published data (see montecarlo.model.tolerances)."""
