"""The zarr v3 results store: layout, provenance, resume/completion markers (docs/store.md).

    import xarray as xr
    ds = xr.open_zarr("RESULTS.zarr")              # (point, realisation) arrays, named dims
    from warpfibre.store import open_store
    st = open_store("RESULTS.zarr")
    st.point_fields(realisation=0, point=3)        # ragged data, one realisation at a time
"""

from .durable import DurableStore, remove_partial_files
from .lock import LOCK_NAME, StoreLock, StoreLocked, read_lock
from .layout import (
    Damage,
    check_target,
    check_writable,
    FAILED,
    FAMILIES,
    MODES,
    OK,
    PENDING,
    ResultStore,
    StoreMismatch,
    Var,
    open_store,
    provenance,
    variables,
)

__all__ = [
    "Damage",
    "LOCK_NAME",
    "StoreLock",
    "StoreLocked",
    "check_target",
    "check_writable",
    "read_lock",
    "DurableStore",
    "FAILED",
    "FAMILIES",
    "MODES",
    "OK",
    "PENDING",
    "ResultStore",
    "StoreMismatch",
    "Var",
    "open_store",
    "provenance",
    "remove_partial_files",
    "variables",
]
