"""A zarr LocalStore whose writes are atomic and can be made durable before a completion marker.

Every key is written to a temporary file in the same directory and renamed
into place, so a reader (or a process killed mid-write) never sees a partly
written chunk: a kill leaves at most a stray ``*.partial`` file, which
:func:`remove_partial_files` cleans up. :meth:`DurableStore.sync` flushes
what was written to disk (``os.sync``) before the caller writes the status
chunk that marks the data complete. Set ``WARPFIBRE_STORE_SYNC=0`` to skip the
flush (data still survives a killed process, not a power cut).

Test hook: ``WARPFIBRE_TEST_WRITE_DELAY=<seconds>`` sleeps half-way through
writing every chunk of an array whose name contains ``WARPFIBRE_TEST_WRITE_MATCH``
(default: any), so a test can kill a run in the middle of a chunk write.
"""

from __future__ import annotations

import asyncio
import os
import time
import uuid
from pathlib import Path

from zarr.core.buffer import Buffer
from zarr.storage import LocalStore

__all__ = ["DurableStore", "remove_partial_files"]

PARTIAL_SUFFIX = ".partial"


def _put(path: Path, data, delay: float) -> int:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{uuid.uuid4().hex}{PARTIAL_SUFFIX}")
    view = memoryview(data).cast("B")
    try:
        with open(tmp, "wb") as f:
            if delay > 0 and len(view) > 1:
                half = len(view) // 2
                f.write(view[:half])
                f.flush()
                time.sleep(delay)
                f.write(view[half:])
            else:
                f.write(view)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return len(view)


class DurableStore(LocalStore):
    """:class:`zarr.storage.LocalStore` with atomic writes, :meth:`sync` and a test-only write delay."""

    async def _set(self, key: str, value: Buffer, exclusive: bool = False) -> None:
        if not self._is_open:
            await self._open()
        self._check_writable()
        if not isinstance(value, Buffer):
            raise TypeError(f"DurableStore.set(): value must be a Buffer, got {type(value)}")
        path = self.root / key
        if exclusive and path.exists():
            raise FileExistsError(str(path))
        delay = 0.0
        d = os.environ.get("WARPFIBRE_TEST_WRITE_DELAY")
        if d and "/c/" in key and os.environ.get("WARPFIBRE_TEST_WRITE_MATCH", "") in key:
            delay = float(d)
        await asyncio.to_thread(_put, path, value.as_buffer_like(), delay)

    @staticmethod
    def sync() -> None:
        """Flush written data to disk (unless WARPFIBRE_STORE_SYNC=0)."""
        if os.environ.get("WARPFIBRE_STORE_SYNC", "1") != "0" and hasattr(os, "sync"):
            os.sync()


def remove_partial_files(root) -> int:
    """Delete ``*.partial`` leftovers of interrupted writes under ``root``; returns how many."""
    n = 0
    for p in Path(root).rglob(f"*{PARTIAL_SUFFIX}"):
        try:
            p.unlink()
            n += 1
        except OSError:
            pass
    return n
