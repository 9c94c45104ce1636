"""Per-control-step arrays of a run, in bounded memory.

Rows go into fixed-size numpy chunks; every full chunk is appended to one raw file per key
in a private spool directory (removed with the Trace), so a run of any length keeps at
most one chunk per key in memory. Reading a key (``trace.array(key)``, ``trace.rows[key]``)
assembles it from the spool; nothing is cached, so the caller holds only what it reads.
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO

import numpy as np

__all__ = ["Trace", "row_blocks", "BLOCK_ROWS"]

_STR = np.dtype("U32")  # the solver status: short names ("solved", "relaxed", ...)
_BLOCK = 1 << 20  # [bytes] copied at a time from the spool into timeseries.npz
# rows the end of a run (validation, summary) reduces at a time: a block of a 14-joint column is
# 7 MB, so its temporaries stay small beside the hour's 40 MB column
BLOCK_ROWS = 65536


class _Rows(Mapping):
    """Read-only view key -> whole column, assembled on access."""

    def __init__(self, trace: Trace):
        self._trace = trace

    @property
    def trace(self) -> Trace:
        """The Trace these rows are read from."""
        return self._trace

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._trace.columns():
            raise KeyError(key)
        return self._trace.array(key)

    def __contains__(self, key: object) -> bool:  # Mapping's own would assemble the column
        return key in self._trace.columns()

    def __iter__(self) -> Iterator[str]:
        return iter(self._trace.columns())

    def __len__(self) -> int:
        return len(self._trace.columns())


class Trace:
    """Per-control-step rows; columns keep the dtype and shape of their first value."""

    def __init__(self, chunk: int = 1024):
        self.chunk = int(chunk)
        self._dtype: dict[str, np.dtype] = {}
        self._shape: dict[str, tuple[int, ...]] = {}
        self._buf: dict[str, np.ndarray] = {}
        self._n_buf = 0  # rows in the current chunk
        self._n_spooled = 0  # rows already on disk
        self._spool: Path | None = None

    @property
    def rows(self) -> Mapping[str, np.ndarray]:
        return _Rows(self)

    def __len__(self) -> int:
        return self._n_spooled + self._n_buf

    def columns(self) -> list[str]:
        """The column names, in the order of the first row."""
        return list(self._dtype)

    def add(self, **kw) -> None:
        if not self._dtype:
            for k, v in kw.items():
                a = np.asarray(v)
                self._dtype[k] = _STR if a.dtype.kind in "US" else a.dtype
                self._shape[k] = a.shape
                self._buf[k] = np.empty((self.chunk, *a.shape), self._dtype[k])
        elif kw.keys() != self._dtype.keys():
            raise KeyError(f"a trace row must have the keys of the first row ({', '.join(self._dtype)})")
        i = self._n_buf
        for k, v in kw.items():
            self._buf[k][i] = v
        self._n_buf = i + 1
        if self._n_buf == self.chunk:
            self._flush()

    def _flush(self) -> None:
        if self._spool is None:
            self._spool = Path(tempfile.mkdtemp(prefix="mjspace-trace-"))
            weakref.finalize(self, shutil.rmtree, self._spool, True)
        for k, b in self._buf.items():
            with open(self._spool / k, "ab") as f:
                f.write(b[: self._n_buf].tobytes())
        self._n_spooled += self._n_buf
        self._n_buf = 0

    def array(self, key: str) -> np.ndarray:
        """The whole column `key` (rows, *shape); empty when the trace has no such key."""
        if key not in self._dtype:
            return np.asarray([])
        dt, shape = self._dtype[key], self._shape[key]
        out = np.empty((len(self), *shape), dt)
        if self._spool is not None:  # read straight into the result: no second copy of the column
            _read_into(self._spool / key, out[: self._n_spooled].reshape(-1).view(np.uint8))
        out[self._n_spooled :] = self._buf[key][: self._n_buf]
        return out

    def read(self, key: str, start: int, stop: int) -> np.ndarray:
        """Rows [start, stop) of column `key` (clipped to the trace), read from the spool and the
        current chunk: what the end of a run reduces one block of rows at a time."""
        dt, shape = self._dtype[key], self._shape[key]
        start, stop = max(0, start), min(stop, len(self))
        out = np.empty((max(0, stop - start), *shape), dt)
        on_disk = min(stop, self._n_spooled) - start
        if on_disk > 0 and self._spool is not None:
            row_bytes = out[:1].nbytes if len(out) else 0
            with open(self._spool / key, "rb") as f:
                f.seek(start * row_bytes)
                _fill(f, out[:on_disk].reshape(-1).view(np.uint8), self._spool / key)
        first = max(start, self._n_spooled)  # rows still in the current chunk
        if stop > first:
            out[first - start :] = self._buf[key][first - self._n_spooled : stop - self._n_spooled]
        return out

    def save(self, path: Path, mjcf_xml: str | None = None) -> None:
        """timeseries.npz: every column (compressed, streamed from the spool a block at a time, so
        an hour's qpos column need not be in memory), and the robot MJCF text (`mjcf_xml`) the
        plant ran, so the file can be validated on its own (``mjspace validate``). Each member is
        the .npy np.save writes (format 1.0 header, C order)."""
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for k in self._dtype:
                with zf.open(f"{k}.npy", "w", force_zip64=True) as f:
                    self._write_npy(k, f)
            if mjcf_xml is not None:
                with zf.open("mjcf_xml.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asarray(mjcf_xml), allow_pickle=False)

    def _write_npy(self, key: str, f: IO[bytes]) -> None:
        dt = self._dtype[key]
        header = {"descr": np.lib.format.dtype_to_descr(dt), "fortran_order": False}
        np.lib.format.write_array_header_1_0(f, {**header, "shape": (len(self), *self._shape[key])})
        if self._spool is not None:
            with open(self._spool / key, "rb") as src:
                shutil.copyfileobj(src, f, _BLOCK)
        f.write(self._buf[key][: self._n_buf].tobytes())


def _read_into(path: Path, out: np.ndarray) -> None:
    """Fill the byte array `out` from the start of file `path`."""
    with open(path, "rb") as f:
        _fill(f, out, path)


def _fill(f: IO[bytes], out: np.ndarray, path: Path) -> None:
    """Fill the byte array `out` from the open file `f`'s current position."""
    n = 0
    while n < out.size:
        got = f.readinto(out[n:].data)  # type: ignore[attr-defined]
        if not got:
            raise EOFError(f"{path}: {n} of {out.size} bytes")
        n += got


def row_blocks(
    rows: Mapping[str, np.ndarray | list], keys: tuple[str, ...] | list[str], block: int | None = None
) -> Iterator[dict[str, np.ndarray]]:
    """Consecutive blocks of `block` rows (default BLOCK_ROWS) of the columns `keys`, in row order.
    From a Trace (``trace.rows``) each block is read from the spool, so no whole column is held;
    from any other mapping (an npz, a replayed log, a dict) each column is read once and sliced.
    No rows: no blocks."""
    block = BLOCK_ROWS if block is None else int(block)
    if isinstance(rows, _Rows):
        tr = rows.trace
        for i in range(0, len(tr), block):
            yield {k: tr.read(k, i, i + block) for k in keys}
        return
    cols = {k: np.asarray(rows[k]) for k in keys}
    n = min((len(c) for c in cols.values()), default=0)
    for i in range(0, n, block):
        yield {k: c[i : i + block] for k, c in cols.items()}
