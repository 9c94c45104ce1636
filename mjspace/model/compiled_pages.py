"""Release the LLVM library's resident pages once numba's kernels are loaded.

``import numba`` maps llvmlite's LLVM (``libllvmlite.so``) and loading the cached kernels
touches about 85 MB of its pages. Once every kernel a run calls is loaded, the closed loop
never runs LLVM again (a compiled kernel is machine code in its own memory; numba's dispatch is
in numba's own C extension), yet the touched pages stay resident. They are clean pages of a
read-only file mapping, so the kernel may drop them at any time and read them back from the
file if LLVM is needed again (a new kernel signature); ``MADV_PAGEOUT`` (Linux 5.4) asks it to
drop them now. Nothing else changes: no data is lost, no code path differs. Elsewhere (another
OS, an older kernel) the call is refused and nothing happens.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

__all__ = ["release_llvm_pages", "LLVM_LIBRARY"]

LLVM_LIBRARY = "libllvmlite.so"
_MADV_PAGEOUT = 21  # linux/mman.h


def release_llvm_pages() -> int:
    """Advise the kernel to drop the resident pages of every mapping of ``LLVM_LIBRARY``
    (only the clean, file-backed ones are dropped). Returns the bytes of address space advised
    (0 where this is not Linux or the call is refused)."""
    if not sys.platform.startswith("linux"):
        return 0
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        with open("/proc/self/maps") as f:
            ranges = [line.split()[0] for line in f if line.rstrip().endswith("/" + LLVM_LIBRARY)]
    except OSError:
        return 0
    madvise = libc.madvise
    madvise.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    advised = 0
    for r in ranges:
        start, stop = (int(x, 16) for x in r.split("-"))
        if madvise(start, stop - start, _MADV_PAGEOUT) == 0:
            advised += stop - start
    return advised
