"""Progress of a sweep: a tqdm bar on a terminal, else a plain line at most every ``every`` seconds."""

from __future__ import annotations

import sys
import time


class Progress:
    """tqdm bar on a terminal; otherwise a plain line at most every ``every`` seconds (and at the end)."""

    def __init__(self, total: int, desc: str, stream=None, every: float = 10.0, enabled: bool | None = None):
        self.stream = stream or sys.stderr
        self.total, self.desc, self.every = total, desc, every
        self.n = self.failed = 0
        self.t0 = self.last = time.monotonic()
        tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.enabled = enabled if enabled is not None else True
        self.bar = None
        if self.enabled and tty and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, file=self.stream, unit="task", dynamic_ncols=True)

    def update(self, failed: bool = False):
        self.n += 1
        self.failed += bool(failed)
        if self.bar is not None:
            self.bar.update(1)
            if failed:
                self.bar.set_postfix(failed=self.failed)
            return
        now = time.monotonic()
        if self.enabled and (now - self.last >= self.every or self.n == self.total):
            self.last = now
            el = now - self.t0
            eta = el / self.n * (self.total - self.n) if self.n else float("nan")
            print(f"{self.desc}: {self.n}/{self.total} ({100 * self.n / max(self.total, 1):.0f} %), "
                  f"{self.failed} failed, {el:.0f} s elapsed, ETA {eta:.0f} s", file=self.stream, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()
