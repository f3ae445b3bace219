"""Parameter sweeps: the full grid of ``--vary`` values (``plan``) run as batches,
here or on a Dask cluster (``run``, ``cluster``), one row of figures of merit per
variation, or statistics over one key (``rows``). The layer's face; its modules import
each other directly."""

from .plan import Vary, grid, parse_vary
from .rows import (
    SWEEP_COLUMNS_DOC,
    SWEEP_FIELDS,
    aggregate,
    sweep_columns,
    sweep_rows,
    write_aggregate_csv,
    write_sweep_csv,
)
from .run import Interrupted, prepare, run_batch, sweep

__all__ = [
    "SWEEP_COLUMNS_DOC",
    "SWEEP_FIELDS",
    "Interrupted",
    "Vary",
    "aggregate",
    "grid",
    "parse_vary",
    "prepare",
    "run_batch",
    "sweep",
    "sweep_columns",
    "sweep_rows",
    "write_aggregate_csv",
    "write_sweep_csv",
]
