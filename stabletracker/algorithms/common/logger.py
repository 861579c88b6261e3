"""Scalars to TensorBoard and to a CSV next to it (same tags), rank-0 only by construction."""

from __future__ import annotations

import csv
from pathlib import Path


class ScalarLogger:
    def __init__(self, run_dir: Path, tensorboard: bool = True) -> None:
        self.csv_path = run_dir / "metrics.csv"
        self._rows_file = self.csv_path.open("a", newline="")
        self._writer = csv.writer(self._rows_file)
        if self.csv_path.stat().st_size == 0:
            self._writer.writerow(["step", "tag", "value"])
        self.tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self.tb = SummaryWriter(log_dir=str(run_dir / "tb"))
            except ImportError:  # tensorboard is optional for library users
                self.tb = None

    def log(self, step: int, scalars: dict[str, float]) -> None:
        for tag, value in scalars.items():
            self._writer.writerow([step, tag, f"{float(value):.6g}"])
            if self.tb is not None:
                self.tb.add_scalar(tag, float(value), step)
        self._rows_file.flush()

    def close(self) -> None:
        self._rows_file.close()
        if self.tb is not None:
            self.tb.close()
