"""The per-step record of a run: one row per controller step (camera frame)."""

from __future__ import annotations

import csv
import itertools
import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Trace columns: time s; true, measured and target image position px; the two ADRC outputs mm/s;
#: hand position mm; ADRC states per axis (z1, z2 px; z3 px/s).
COLUMNS: tuple[str, ...] = (
    "t", "p_x", "p_y", "pm_x", "pm_y", "p_ref_x", "p_ref_y", "u_x", "u_y",
    "w_x", "w_y", "w_z", "z1_x", "z2_x", "z3_x", "z1_y", "z2_y", "z3_y",
)
INDEX = {name: i for i, name in enumerate(COLUMNS)}


@dataclass(frozen=True)
class Trace:
    """Columns of a run as float arrays of equal length (``trace["p_x"]``)."""

    data: np.ndarray  # (steps, len(COLUMNS))

    @classmethod
    def from_rows(cls, rows: list[tuple[float, ...]]) -> Trace:
        """A trace from the row tuples Simulation.step returns."""
        n = len(COLUMNS)
        flat = np.fromiter(itertools.chain.from_iterable(rows), dtype=float, count=len(rows) * n)
        return cls(flat.reshape(-1, n))

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, INDEX[name]]

    def __len__(self) -> int:
        return self.data.shape[0]

    def save(self, path: str | Path) -> None:
        """Write the trace as .csv (header + one row per step) or .npz (one array per column)."""
        with TraceWriter(path) as writer:
            writer.write(self.data)


class TraceWriter:
    """Streams trace rows to a .csv or .npz file chunk by chunk, in bounded memory.

    .csv: a header, then one row per step (%.10g). .npz: one float64 array per column, compressed
    (what ``numpy.load`` reads). Rows go to a temporary file beside the target, which replaces the
    target only when the writer closes without error, so a failed run never leaves a half-written
    trace; errors name the user's path, never the temporary file.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.suffix not in (".csv", ".npz"):
            raise ValueError(f"{self.path}: trace files end in .csv or .npz")
        self.rows = 0
        self._tmp: str | None = None
        self._raw: str | None = None
        try:
            fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp",
                                             dir=self.path.parent)
            if self.path.suffix == ".csv":
                self._handle = os.fdopen(fd, "w", newline="")
                self._csv = csv.writer(self._handle)
                self._csv.writerow(COLUMNS)
            else:  # rows as raw float64, turned into one array per column on close
                os.close(fd)
                fd, self._raw = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".rows",
                                                 dir=self.path.parent)
                self._handle = os.fdopen(fd, "wb")
        except OSError as exc:
            self._discard()
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None

    def write(self, rows: np.ndarray) -> None:
        """Append rows (n, len(COLUMNS))."""
        rows = np.ascontiguousarray(rows, dtype=float).reshape(-1, len(COLUMNS))
        try:
            if self.path.suffix == ".csv":
                self._csv.writerows(np.char.mod("%.10g", rows).tolist())
            else:
                self._handle.write(rows.tobytes())
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None
        self.rows += len(rows)

    def close(self) -> None:
        """Finish the file and put it in place."""
        try:
            self._handle.close()
            if self.path.suffix == ".npz":
                self._columns_to_npz()
            os.chmod(self._tmp, 0o644 & ~_umask())
            os.replace(self._tmp, self.path)
            self._tmp = None
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None
        finally:
            self._discard()

    def _columns_to_npz(self) -> None:
        n = self.rows
        data = (np.memmap(self._raw, dtype=float, mode="r", shape=(n, len(COLUMNS)))
                if n else np.zeros((0, len(COLUMNS))))
        with zipfile.ZipFile(self._tmp, "w", zipfile.ZIP_DEFLATED, allowZip64=True) as z:
            for k, name in enumerate(COLUMNS):
                with z.open(f"{name}.npy", "w", force_zip64=True) as out:
                    col = data[:, k]
                    np.lib.format.write_array_header_1_0(
                        out, {"descr": "<f8", "fortran_order": False, "shape": (n,)})
                    for lo in range(0, n, 1 << 20):  # 8 MB at a time
                        out.write(np.ascontiguousarray(col[lo:lo + (1 << 20)]).tobytes())
        del data

    def _discard(self) -> None:
        for name in ("_raw", "_tmp"):
            path = getattr(self, name, None)
            if path is not None:
                try:
                    os.unlink(path)
                except OSError:
                    pass
                setattr(self, name, None)

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if kind is None:
            self.close()
        else:
            try:
                self._handle.close()
            finally:
                self._discard()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
