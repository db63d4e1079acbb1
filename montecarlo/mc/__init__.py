"""Monte Carlo: a validated study, its reproducible random errors, chunks of samples through
the fast path, the run-time audit against the exact solver, and the yields.
"""
