"""One row format for every acceptance command: figure, value, target, PASS/FAIL (or nothing for a plain figure)."""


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
