"""Monte Carlo campaigns: a scenario plus a sweep, run on Dask distributed (docs/api.md,
"Campaigns"; docs/adr/0006-campaigns-on-dask.md).

``plan``: the spec -> units (validated, converted); ``store``: the campaign's files
(manifest, status, cancel marker) in its output folder; ``runner``: the Dask side
(submit the pieces, publish units, write the status). Only ``runner`` needs the
``campaign`` extra (dask, distributed, pyarrow, fsspec); nothing here runs at import.
"""

from __future__ import annotations

import importlib

EXTRA_MODULES = ("distributed", "pyarrow.parquet", "fsspec")


def missing_extra() -> list[str]:
    """The modules of the ``campaign`` extra that cannot be imported (none: campaigns run)."""
    missing = []
    for m in EXTRA_MODULES:
        try:
            importlib.import_module(m)
        except ImportError:
            missing.append(m.split(".")[0])
    return missing
