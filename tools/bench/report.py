"""One row format for every acceptance command: figure, value, target, PASS/FAIL (or nothing for a plain figure);
and the one timing rule of the benchmarks."""
import time

import numpy as np


def median_ms(fn, repeats: int) -> float:
    """Median wall time of fn in ms over `repeats` calls, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


class Report:
    def __init__(self, name_width: int = 58):
        self.failures = 0
        self.width = name_width

    def row(self, name: str, value: str, target: str, ok: bool | None) -> bool:
        """ok: True/False is judged against the target; None prints a figure without a verdict."""
        self.failures += 0 if ok in (None, True) else 1
        mark = "" if ok is None else ("PASS" if ok else "FAIL")
        print(f"  {name:<{self.width}} {value:>22}   target {target:<20} {mark}")
        return ok is not False

    def summary(self) -> int:
        print("all targets met" if not self.failures else f"{self.failures} target(s) missed")
        return 1 if self.failures else 0
