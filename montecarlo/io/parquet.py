"""Parquet files written atomically, stamped in their metadata with the run and chunk they
belong to (:data:`CHECKPOINT_KEY`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..mc.chunks import ERRORS, PIN_ERRORS
from ..mc.placing import POSITIONS
from .files import atomic_write

CHECKPOINT_KEY = b"montecarlo"  # the Parquet metadata naming a checkpoint's run and chunk


def write_parquet(path: Path, frame: pd.DataFrame, stamp: dict | None = None) -> None:
    """Write a Parquet file atomically; ``stamp`` goes into its metadata (:data:`CHECKPOINT_KEY`)."""
    import pyarrow as pa

    _write_table(path, pa.Table.from_pandas(frame, preserve_index=False), stamp)


def write_samples(path: Path, frame: pd.DataFrame, stamp: dict | None = None) -> None:
    """:func:`write_parquet` for a chunk's samples, the sampled errors as fixed-size lists
    (one value per lobe, per bore, per pin): arrow builds those from one array, eight times faster
    than from a list of arrays."""
    import pyarrow as pa

    every = (*ERRORS, *PIN_ERRORS, *(name for pair in POSITIONS for name in pair))
    lists = [name for name in every if name in frame.columns]
    table = pa.Table.from_pandas(frame.drop(columns=lists), preserve_index=False)
    for name in lists:  # back in the frame's column order
        values = np.stack(frame[name].to_numpy()) if len(frame) else np.empty((0, 0))
        width = values.shape[1]
        column = (
            pa.FixedSizeListArray.from_arrays(pa.array(values.ravel(), pa.float64()), width)
            if width
            else pa.array([[] for _ in range(len(frame))], pa.list_(pa.float64()))
        )
        table = table.add_column(frame.columns.get_loc(name), name, column)
    _write_table(path, table, stamp)


def _write_table(path: Path, table, stamp: dict | None) -> None:
    import pyarrow.parquet as pq

    if stamp is not None:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), CHECKPOINT_KEY: json.dumps(stamp)})
    atomic_write(path, lambda p: pq.write_table(table, p))
