"""The user's push at the end effector (spec section 1, thesis chapter 3).

The thesis's user pushes with a force constant in the Frenet frame of the
path at the current point: ``F_bar = F_u u + F_p p + F_b b`` (2-link spec:
``[2, 2]`` N, 3-link: ``[2, 1, 2]`` N).  A therapist would also try:

``constant``  the thesis's push, from t = 0 (or ``start_time``);
``ramp``      the same push rising linearly from 0 over ``ramp_time`` after ``start_time``;
``stop``      the push held, then released at ``stop_time`` (linearly over ``fall_time``,
              0 = at once): the robot must come to rest (passivity);
``table``     a time table ``t, F_u, F_p[, F_b]`` (linear interpolation, held before the first
              and after the last row), from a CSV file path or given inline (rows separated by
              newlines or ``;``, values by commas; a non-numeric first row is a header).

``frame = "frenet"`` (default) reads the force components in the Frenet frame
``(u, p, b)`` given as inputs; ``frame = "inertial"`` takes them as inertial
components directly (then ``u, p, b`` are ignored).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from pathlib import Path
from typing import Any

PROFILES = ("constant", "ramp", "stop", "table")
FRAMES = ("frenet", "inertial")


def parse_table(text: str) -> list[tuple[float, ...]]:
    """Rows ``(t, F_1, F_2[, F_3])`` from a CSV path or inline CSV text; times strictly increasing."""
    source = text.strip()
    if not source:
        raise ValueError("profile 'table' needs a table (CSV path or inline rows)")
    if "\n" not in source and ";" not in source and "," not in source:
        path = Path(source)
        if not path.is_file():
            raise ValueError(f"patient force table {source!r}: no such file")
        source = path.read_text()
        where = str(path)
    elif "\n" not in source and ";" not in source and Path(source).is_file():
        source = Path(source).read_text()
        where = text.strip()
    else:
        where = "inline table"
    rows: list[tuple[float, ...]] = []
    lines = [ln.strip() for ln in source.replace(";", "\n").splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    for number, line in enumerate(lines, start=1):
        cells = [c.strip() for c in line.split(",")]
        try:
            values = tuple(float(c) for c in cells)
        except ValueError:
            if number == 1 and not rows:
                continue  # header
            raise ValueError(f"{where}, row {number}: not a number in {line!r}") from None
        if len(values) < 3 or len(values) > 4:
            raise ValueError(f"{where}, row {number}: expected t, F_1, F_2[, F_3], got {len(values)} values")
        if rows and values[0] <= rows[-1][0]:
            raise ValueError(f"{where}, row {number}: time {values[0]} does not increase")
        rows.append(values + (0.0,) * (4 - len(values)))
    if not rows:
        raise ValueError(f"{where}: no rows")
    return rows


class Patient:
    """Force profile times the Frenet frame: ``outputs(t, {u, p, b}) -> {F, F_frenet_now}``."""

    def __init__(
        self,
        force: Sequence[float],
        profile: str = "constant",
        start_time: float = 0.0,
        ramp_time: float = 1.0,
        stop_time: float = 5.0,
        fall_time: float = 0.0,
        table: str = "",
        frame: str = "frenet",
    ) -> None:
        if profile not in PROFILES:
            raise ValueError(f"patient profile must be one of {PROFILES}, got {profile!r}")
        if frame not in FRAMES:
            raise ValueError(f"patient frame must be one of {FRAMES}, got {frame!r}")
        if ramp_time < 0.0 or fall_time < 0.0:
            raise ValueError("ramp_time and fall_time must be >= 0")
        self.force = tuple(float(f) for f in force) + (0.0,) * (3 - len(force))
        self.profile = profile
        self.start_time = float(start_time)
        self.ramp_time = float(ramp_time)
        self.stop_time = float(stop_time)
        self.fall_time = float(fall_time)
        self.frame = frame
        self.rows = parse_table(table) if profile == "table" else []
        self._times = [r[0] for r in self.rows]

    def scale(self, t: float) -> float:
        """The push's magnitude factor at ``t`` (profiles constant, ramp, stop)."""
        if t < self.start_time:
            return 0.0
        if self.profile == "ramp":
            if self.ramp_time == 0.0:
                return 1.0
            return min(1.0, (t - self.start_time) / self.ramp_time)
        if self.profile == "stop":
            if t < self.stop_time:
                return 1.0
            if self.fall_time == 0.0:
                return 0.0
            return max(0.0, 1.0 - (t - self.stop_time) / self.fall_time)
        return 1.0

    def components(self, t: float) -> tuple[float, float, float]:
        """Force components (Frenet or inertial, per ``frame``) at ``t``."""
        if self.profile != "table":
            k = self.scale(t)
            return (k * self.force[0], k * self.force[1], k * self.force[2])
        rows = self.rows
        if t <= rows[0][0]:
            return rows[0][1:4]
        if t >= rows[-1][0]:
            return rows[-1][1:4]
        i = bisect.bisect_right(self._times, t)
        t0, t1 = rows[i - 1][0], rows[i][0]
        w = (t - t0) / (t1 - t0)
        return tuple(a + w * (b - a) for a, b in zip(rows[i - 1][1:4], rows[i][1:4], strict=False))  # type: ignore[return-value]

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        comp = self.components(t)
        if self.frame == "inertial":
            force = list(comp)
        else:
            u, p, b = inputs["u"], inputs["p"], inputs["b"]
            force = [comp[0] * u[i] + comp[1] * p[i] + comp[2] * b[i] for i in range(3)]
        return {"F": force, "F_frenet": list(comp)}

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        """No states: the push is a function of time and the current frame."""
