"""What the bench ran on: figures from two machine classes differ by more than their noise.

Moved from AVX-512 machines to an AVX2 one (2026-12-23, AMD EPYC without AVX-512), the same code
gave a plant 1.1-1.7 ms a control period against 0.87 ms and mink's step 249-261 us against
161-174 us: a figure is compared only with figures of the same `cpu` and `simd`.
"""

from __future__ import annotations

import os
import platform

from ..model.disk_cache import cpu_features

__all__ = ["machine", "simd_level"]


def simd_level() -> str:
    """ "avx512", "avx2" or "other": the widest x86 vector extension numpy dispatches to here, which
    OpenBLAS's kernels and numba's code follow too (so the last digits of a run follow it)."""
    has = cpu_features()  # (empty without numpy's private list: no level claimed)
    return "avx512" if "AVX512F" in has else "avx2" if "AVX2" in has else "other"


def machine() -> dict:
    """{"cpu": model name, "cores": logical cores, "simd": simd_level(), "load_average_1min": at the call}."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return {"cpu": cpu, "cores": os.cpu_count(), "simd": simd_level(), "load_average_1min": load}
