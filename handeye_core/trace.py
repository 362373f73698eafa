"""The per-step record of a run: one row per controller step (camera frame)."""

from __future__ import annotations

import csv
import itertools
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
        path = Path(path)
        if path.suffix == ".npz":
            np.savez_compressed(path, **{name: self[name] for name in COLUMNS})
        elif path.suffix == ".csv":
            with path.open("w", newline="") as handle:
                writer = csv.writer(handle)
                writer.writerow(COLUMNS)
                writer.writerows(np.char.mod("%.10g", self.data).tolist())
        else:
            raise ValueError(f"{path}: trace files end in .csv or .npz")
