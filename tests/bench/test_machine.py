"""The bench names the machine it ran on; its SIMD level agrees with the kernel's own CPU flags."""

from __future__ import annotations

from pathlib import Path

import pytest

from mjspace.bench.machine import machine, simd_level

CPUINFO = Path("/proc/cpuinfo")


@pytest.mark.skipif(not CPUINFO.exists(), reason="no /proc/cpuinfo (not Linux)")
def test_simd_level_matches_the_kernels_cpu_flags():
    flags = set(next(ln for ln in CPUINFO.read_text().splitlines() if ln.startswith("flags")).split(":", 1)[1].split())
    assert simd_level() == ("avx512" if "avx512f" in flags else "avx2" if "avx2" in flags else "other")


def test_machine_says_what_ran_the_bench():
    m = machine()
    assert set(m) == {"cpu", "cores", "simd", "load_average_1min"}
    assert isinstance(m["cpu"], str) and m["cpu"] and m["cores"] >= 1 and m["simd"] == simd_level()
