"""One progress display for long work (training, evaluation): a tqdm bar in a terminal; in a log
file (no terminal) a flushed line every 30 s instead, because a bar's carriage returns would sit
in the line buffer until the end. The line's ETA is the rate since the first update: that one's
time holds what happens once (a first training on a machine compiles for ~40 s before its first
window ends, which would have put hours on the first ETA); until a second update it reads "?"."""

from __future__ import annotations

import sys
import time

LOG_EVERY_S = 30.0


class Progress:
    """``update(k)`` after k more of ``total`` units; ``note(**values)`` shows values beside it."""

    def __init__(self, desc: str, total: int, initial: int = 0, unit: str = "step") -> None:
        self.desc, self.total, self.done, self.unit = desc, total, initial, unit
        self.initial = initial
        self.t0 = self.last = time.perf_counter()
        self.first: tuple[float, int] | None = None  # (time, done) at the first update
        self.notes: dict[str, str] = {}
        self.bar = None
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=desc, unit=unit, unit_scale=True, leave=False,
                            dynamic_ncols=True, file=sys.stderr, mininterval=2.0)  # fmt: skip

    def update(self, k: int) -> None:
        self.done += k
        if self.bar is not None:
            self.bar.update(k)
            return
        now = time.perf_counter()
        if self.first is None and self.done > self.initial:
            self.first = (now, self.done)
        if now - self.last >= LOG_EVERY_S and self.done > self.initial:
            self.last = now
            assert self.first is not None
            t1, done1 = self.first
            left = self.total - self.done
            if left <= 0:
                eta = "0 s"
            elif self.done > done1:
                eta = f"{left * (now - t1) / (self.done - done1):.0f} s"
            else:
                eta = "?"
            notes = "".join(f", {k} {v}" for k, v in self.notes.items())
            print(f"{self.desc}: {self.done}/{self.total} {self.unit}s, {now - self.t0:.0f} s, ETA {eta}{notes}",
                  file=sys.stderr, flush=True)  # fmt: skip

    def note(self, **values: str) -> None:
        self.notes.update(values)
        if self.bar is not None:
            self.bar.set_postfix(self.notes)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
