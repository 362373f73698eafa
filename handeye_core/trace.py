"""The per-step record of a run: one row per controller step (camera frame)."""

from __future__ import annotations

import contextlib
import csv
import itertools
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .files import atomic_writer

#: Trace columns: time s; true, measured and target image position px; the two ADRC outputs mm/s;
#: hand position mm; ADRC states per axis (z1, z2 px; z3 px/s).
COLUMNS: tuple[str, ...] = (
    "t", "p_x", "p_y", "pm_x", "pm_y", "p_ref_x", "p_ref_y", "u_x", "u_y",
    "w_x", "w_y", "w_z", "z1_x", "z2_x", "z3_x", "z1_y", "z2_y", "z3_y",
)
#: An image-mode run's rows (camera.measure = "image") carry one column more: lost, 1.0 on a frame
#: where the detector found no marker (the law was given the last measurement), else 0.0.
IMAGE_COLUMNS: tuple[str, ...] = COLUMNS + ("lost",)
INDEX = {name: i for i, name in enumerate(IMAGE_COLUMNS)}


def columns_of(width: int) -> tuple[str, ...]:
    """The column names of rows this wide (18: projection mode; 19: image mode)."""
    if width == len(COLUMNS):
        return COLUMNS
    if width == len(IMAGE_COLUMNS):
        return IMAGE_COLUMNS
    raise ValueError(f"trace rows have {len(COLUMNS)} or {len(IMAGE_COLUMNS)} columns, not {width}")


def with_lost_column(rows: np.ndarray) -> np.ndarray:
    """Rows with the lost column (IMAGE_COLUMNS): projection rows get 0.0 (never lost)."""
    if rows.shape[-1] == len(IMAGE_COLUMNS):
        return rows
    out = np.zeros(rows.shape[:-1] + (len(IMAGE_COLUMNS),))
    out[..., :len(COLUMNS)] = rows
    return out


@dataclass(frozen=True)
class Trace:
    """Columns of a run as float arrays of equal length (``trace["p_x"]``)."""

    data: np.ndarray  # (steps, len(COLUMNS)), or (steps, len(IMAGE_COLUMNS)) in image mode

    @classmethod
    def from_rows(cls, rows: list[tuple[float, ...]]) -> Trace:
        """A trace from the row tuples Simulation.step returns."""
        n = len(rows[0]) if rows else len(COLUMNS)
        flat = np.fromiter(itertools.chain.from_iterable(rows), dtype=float, count=len(rows) * n)
        return cls(flat.reshape(-1, n))

    @property
    def columns(self) -> tuple[str, ...]:
        return columns_of(self.data.shape[1])

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "lost" and self.data.shape[1] == len(COLUMNS):
            return np.zeros(len(self.data))  # the projection is never lost
        return self.data[:, INDEX[name]]

    def __len__(self) -> int:
        return self.data.shape[0]

    def save(self, path: str | Path) -> None:
        """Write the trace as .csv (header + one row per step) or .npz (one array per column)."""
        with TraceWriter(path, self.columns) as writer:
            writer.write(self.data)


class TraceWriter:
    """Streams trace rows to a .csv or .npz file chunk by chunk, in bounded memory.

    .csv: a header, then one row per camera frame, each float written as ``repr`` writes it (the
    shortest text that reads back to the same float64: a CSV trace replays bit for bit).
    .npz: one float64 array per column, compressed
    (what ``numpy.load`` reads); the rows wait in a temporary file of the system's temp folder
    and are written column by column on close. The file is written through
    files.atomic_writer: it replaces the target only when the writer closes without error, so a
    failed run never leaves a half-written trace, and errors name the user's path.
    """

    def __init__(self, path: str | Path, columns: tuple[str, ...] | None = None):
        """``columns``: COLUMNS or IMAGE_COLUMNS; by default those of the first rows written."""
        self.path = Path(path)
        if self.path.suffix not in (".csv", ".npz"):
            raise ValueError(f"{self.path}: trace files end in .csv or .npz")
        self.rows = 0
        self.columns = columns
        self._npz = self.path.suffix == ".npz"
        self._stack = contextlib.ExitStack()
        self._handle = self._stack.enter_context(atomic_writer(self.path, binary=self._npz))
        if self._npz:
            self._raw = self._stack.enter_context(tempfile.TemporaryFile())
        else:
            self._csv = csv.writer(self._handle)
            if columns is not None:
                self._csv.writerow(columns)

    def write(self, rows: np.ndarray) -> None:
        """Append rows (n, len(self.columns))."""
        rows = np.ascontiguousarray(rows, dtype=float)
        width = rows.shape[-1] if rows.ndim == 2 else len(self.columns or COLUMNS)
        if self.columns is None:
            self.columns = columns_of(width)
            if not self._npz:
                self._csv.writerow(self.columns)
        rows = rows.reshape(-1, len(self.columns))
        try:
            if self._npz:
                self._raw.write(rows.tobytes())
            else:
                # csv writes a Python float by repr: the shortest exact round-trip text
                self._csv.writerows(rows.tolist())
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None
        self.rows += len(rows)

    def close(self) -> None:
        """Finish the file and put it in place."""
        if self.columns is None:  # no rows written
            self.columns = COLUMNS
            if not self._npz:
                self._csv.writerow(COLUMNS)
        try:
            if self._npz:
                self._columns_to_npz()
        except BaseException:
            self._stack.__exit__(*sys.exc_info())
            raise
        self._stack.close()

    def abort(self) -> None:
        """Give the file up (after a failed write): its temporary is removed, the target is left
        as it was."""
        error = OSError("trace abandoned")
        with contextlib.suppress(OSError):
            self._stack.__exit__(OSError, error, None)

    def _columns_to_npz(self) -> None:
        n, width = self.rows, len(self.columns)
        self._raw.flush()
        data = (np.memmap(self._raw, dtype=float, mode="r", shape=(n, width)) if n
                else np.zeros((0, width)))
        with zipfile.ZipFile(self._handle, "w", zipfile.ZIP_DEFLATED, allowZip64=True) as z:
            for k, name in enumerate(self.columns):
                with z.open(f"{name}.npy", "w", force_zip64=True) as out:
                    np.lib.format.write_array_header_1_0(
                        out, {"descr": "<f8", "fortran_order": False, "shape": (n,)})
                    for lo in range(0, n, 1 << 20):  # 8 MB at a time
                        out.write(np.ascontiguousarray(data[lo:lo + (1 << 20), k]).tobytes())
        del data

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if kind is None:
            self.close()
        else:
            self._stack.__exit__(kind, exc, tb)
