"""Running studies: run folders, checkpoints and resume, locks, executors (Dask included),
the JSON records.
"""
