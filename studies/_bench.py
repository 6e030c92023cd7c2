"""Small helpers shared by the benchmark scripts (no heavy imports: runs on the GPU machine too)."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import numpy as np


def cpu_model() -> str:
    """The CPU's model name and core count, as every reported number must name its device."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip() + f" ({os.cpu_count()} cores)"
    except OSError:
        pass
    return (platform.processor() or platform.machine()) + f" ({os.cpu_count()} cores)"


def median_time(fn, repeat: int, sync=lambda: None) -> float:
    """Median wall time of ``fn()`` over ``repeat`` calls, ``sync()`` before and after each."""
    ts = []
    for _ in range(repeat):
        sync()
        t = time.perf_counter()
        fn()
        sync()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))
