"""Metrics printed at the end of ``cosim run``: one module per system kind.

Each module ``cosim/metrics/<kind>.py`` (``sbw.py``, ``rehab.py``, ...) has
``applies(system) -> bool`` (decided by instance names) and
``compute(results, system) -> Metrics``.  :func:`evaluate` runs every module
that applies and merges what they report; a module that is not installed is
skipped, one that raises is reported as a line (a metric bug must not lose a
finished run).

A metric whose columns were not recorded (``cosim run --record 'arm_plant.*'``)
is not computed: the module calls :meth:`Metrics.skip` with the metric and the
missing columns, and :func:`evaluate` says in ONE line which metrics were
skipped and which columns each needs (no KeyError, no NaN figures).
"""

from __future__ import annotations

import importlib
import pkgutil
import re
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Metrics:
    values: dict[str, float] = field(default_factory=dict)
    lines: list[str] = field(default_factory=list)
    violations: list[str] = field(default_factory=list)
    #: (metric, columns it needs that were not recorded)
    skipped: list[tuple[str, list[str]]] = field(default_factory=list)

    def skip(self, metric: str, missing: list[str]) -> None:
        self.skipped.append((metric, list(missing)))


def missing_columns(results: Any, names: list[str]) -> list[str]:
    """The columns of ``names`` that ``results`` does not have."""
    return [n for n in names if n not in results]


def skipped_line(skipped: list[tuple[str, list[str]]]) -> str:
    """One line naming every skipped metric and the columns it needs (a vector's elements as
    ``e_1[1..3]``)."""
    parts = []
    for metric, columns in skipped:
        parts.append(f"{metric} (needs {', '.join(_compact(columns))})")
    return (f"metrics skipped, their columns were not recorded (record them or drop --record): "
            f"{'; '.join(parts)}")


def _compact(columns: list[str]) -> list[str]:
    """``a[1], a[2], a[3], b`` -> ``a[1..3], b``."""
    out: list[str] = []
    vectors: dict[str, list[int]] = {}
    order: list[str] = []
    for c in columns:
        if c.endswith("]") and "[" in c:
            base, _, index = c[:-1].rpartition("[")
            if index.isdigit():
                if base not in vectors:
                    vectors[base] = []
                    order.append(base)
                vectors[base].append(int(index))
                continue
        order.append(c)
    for name in order:
        if name in vectors:
            idx = sorted(vectors[name])
            out.append(f"{name}[{idx[0]}]" if len(idx) == 1 else f"{name}[{idx[0]}..{idx[-1]}]")
        else:
            out.append(name)
    return out


_CLAIM = re.compile(r"^\s*\[(PASS|FAIL)\b")


def verdict_line(lines: list[str]) -> str | None:
    """The one line that ends a claim block: PASS, FAIL with the count, or the thesis's own result
    when every failed claim is marked as one (``known: the thesis's own result``); None without a
    judged claim."""
    judged = [line for line in lines if _CLAIM.match(line)]
    if not judged:
        return None
    failed = [line for line in judged if _CLAIM.match(line).group(1) == "FAIL"]  # type: ignore[union-attr]
    if not failed:
        return f"  verdict: PASS ({len(judged)} claims)"
    known = [line for line in failed if "known: the thesis's own result" in line]
    if len(known) == len(failed):
        return (f"  verdict: as in the thesis ({len(failed)} of {len(judged)} claims failed, each the "
                "thesis's own known result, marked on its line)")
    new = len(failed) - len(known)
    also = f"; {len(known)} more the thesis's known result" if known else ""
    return f"  verdict: FAIL ({new} of {len(judged)} claims failed{also})"


def kinds() -> list[str]:
    """Names of the metric modules installed next to this file."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def evaluate(system: Any, results: Any) -> Metrics:
    """Merge the metrics of every module whose ``applies(system)`` is true."""
    merged = Metrics()
    for kind in kinds():
        try:
            module = importlib.import_module(f"{__name__}.{kind}")
        except ImportError:
            continue
        applies = getattr(module, "applies", None)
        compute = getattr(module, "compute", None)
        if applies is None or compute is None:
            continue
        try:
            if not applies(system):
                continue
            m = compute(results, system)
        except Exception as exc:  # noqa: BLE001 - report, do not lose the run
            merged.lines.append(f"metrics {kind}: could not be computed ({type(exc).__name__}: {exc})")
            continue
        merged.values.update({f"{kind}.{k}" if f"{kind}." not in k else k: v for k, v in m.values.items()})
        merged.lines.extend(m.lines)
        verdict = verdict_line(m.lines)
        if verdict:
            merged.lines.append(verdict)
        merged.violations.extend(m.violations)
        merged.skipped.extend(getattr(m, "skipped", []))
    if merged.skipped:
        merged.lines.append(skipped_line(merged.skipped))
    return merged
