"""The planned path table (tier 1 output, read by tier 2): r_d(s) and what the generator needs.

Contents, on a uniform grid of s (the planner's step, default 2.5e-4): ``r``,
``r'``, ``r''``, ``r'''``, the Frenet frame ``u``, ``p``, ``b``, curvature
``kappa`` and torsion ``tau``, and ``psi1, psi2, psi3, Psi``.
``r'`` is the filter's right-hand side at each node (exact for the RK4
solution); ``r''`` and ``r'''`` are second-order central differences of
``r'`` and ``r''`` along the grid.

Frenet frame (spec section 4): ``u = r'/|r'|``, ``p = u'/|u'|``, ``b = u x p``,
``kappa = |r' x r''|/|r'|^3``, ``tau = r'.(r'' x r''')/|r' x r''|^2``.  In
the plane: signed ``kappa = (x'y'' - y'x'')/|r'|^3``, ``p`` = ``u`` rotated
by +90 degrees, ``b`` is None and ``tau`` = 0.

``lookup(s)`` (a :class:`PathPoint` of float tuples) interpolates with cubic
Hermite pieces: ``r`` from (r, r'), ``r'`` from (r', r''), ``r''`` from
(r'', r'''), ``r'''`` linearly; the frame, kappa and tau are computed from the
interpolated derivatives (so they are consistent with each other), the
measures linearly.  O(1): the grid is uniform.

Past the end: the planned contour is not periodic in its first lap (it starts
at x_d(0)); from the second lap on it is (the filter forgets its start like
exp(-gamma3 s), ~1e-11 after a lap).  For ``s > s_end`` the table repeats its
last full lap: ``s -> s_end - period + (s - s_end + period) mod period``
(``periodic_mismatch`` says how well the seam closes).  ``s < 0`` is clamped
to 0.

How the controller FMU gets its table (an SSP alone must be enough):
:func:`~.planner.planned_table` plans from the scenario and arm (both built from the
controller's parameters) at initialization, and caches the result on disk
under ``$HAPTIC_COSIM_CACHE`` (default ``~/.cache/haptic-cosim/paths``) keyed
by a hash of every planning input and of the planner's source code, so only
the first run on a machine pays the planning time (about a second or two per
lap: ``meta["planning_seconds"]``).  A cache that cannot be written is
skipped silently.  Every entry carries its planning key and a SHA-256 of key
and content; an entry that does not verify (truncated, empty, NaN-filled,
altered numbers, another key) is discarded with a logged warning and the
table is planned again.  A table written by ``cosim plan -o table.csv`` loads with
:meth:`PathTable.from_csv`.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import math
import os
import weakref
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

if TYPE_CHECKING:  # types only: this module imports no other module of the package
    from .arms import ElbowArm3, PlanarArm2
    from .scenarios import Scenario

Vec = tuple[float, ...]

#: where cached tables go (under the home directory) unless $HAPTIC_COSIM_CACHE says otherwise
DEFAULT_CACHE_SUBDIR = Path(".cache") / "haptic-cosim" / "paths"


class PathPoint(NamedTuple):
    """Everything the table knows at one s (vectors as float tuples of the table's dim)."""

    s: float
    r: Vec
    dr: Vec
    ddr: Vec
    dddr: Vec
    u: Vec
    p: Vec
    b: Vec | None
    kappa: float
    tau: float
    speed: float  # |r'|
    psi1: float
    psi2: float
    psi3: float
    Psi: float


def _cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def frenet(dr: Vec, ddr: Vec, dddr: Vec) -> tuple[Vec, Vec, Vec | None, float, float, float]:
    """(u, p, b, kappa, tau, |r'|) from r', r'', r''' (2-D: signed kappa, b None, tau 0)."""
    if len(dr) == 2:
        speed = math.hypot(dr[0], dr[1])
        u = (dr[0] / speed, dr[1] / speed)
        kappa = (dr[0] * ddr[1] - dr[1] * ddr[0]) / speed**3
        return u, (-u[1], u[0]), None, kappa, 0.0, speed
    speed = math.sqrt(dr[0] * dr[0] + dr[1] * dr[1] + dr[2] * dr[2])
    u = (dr[0] / speed, dr[1] / speed, dr[2] / speed)
    c = _cross(dr, ddr)
    c_norm = math.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
    kappa = c_norm / speed**3
    if c_norm == 0.0:  # straight piece: any normal will do, keep it continuous-ish
        helper = (0.0, 0.0, 1.0) if abs(u[2]) < 0.9 else (1.0, 0.0, 0.0)
        b = _cross(u, helper)
        nb = math.sqrt(sum(x * x for x in b))
        b = tuple(x / nb for x in b)
        return u, _cross(b, u), b, 0.0, 0.0, speed
    b = (c[0] / c_norm, c[1] / c_norm, c[2] / c_norm)
    p = _cross(b, u)
    tau = (c[0] * dddr[0] + c[1] * dddr[1] + c[2] * dddr[2]) / (c_norm * c_norm)
    return u, p, b, kappa, tau, speed


class PathTable:
    """r_d(s) on a uniform grid s_i = i*ds, i = 0..N-1, with derivatives, frame and measures."""

    def __init__(
        self,
        ds: float,
        r: np.ndarray,
        dr: np.ndarray,
        ddr: np.ndarray,
        dddr: np.ndarray,
        psi: np.ndarray,
        period: float,
        meta: dict[str, Any] | None = None,
    ) -> None:
        r = np.asarray(r, dtype=float)
        if r.ndim != 2 or r.shape[1] not in (2, 3) or len(r) < 3:
            raise ValueError(f"path table needs >= 3 rows of 2 or 3 coordinates, got shape {r.shape}")
        self.ds = float(ds)
        self.dim = r.shape[1]
        self.r, self.dr = r, np.asarray(dr, dtype=float)
        self.ddr, self.dddr = np.asarray(ddr, dtype=float), np.asarray(dddr, dtype=float)
        self.psi = np.asarray(psi, dtype=float)  # columns psi1, psi2, psi3, Psi
        self.period = float(period)
        self.meta = dict(meta or {})
        self.s = np.arange(len(r)) * self.ds
        self.s_end = float(self.s[-1])
        if self.s_end < self.period:
            raise ValueError(
                f"path table covers s in [0, {self.s_end:.4g}], less than one lap ({self.period:.4g})"
            )
        self.lap_start = self.s_end - self.period
        # flat lists of floats (row i at [i*dim, (i+1)*dim)) for the O(1) lookup hot path: the same
        # numbers as the arrays, without a tuple per row (building 300 000 of those was a third of a
        # run's start-up)
        self._r = self.r.ravel().tolist()
        self._dr = self.dr.ravel().tolist()
        self._ddr = self.ddr.ravel().tolist()
        self._dddr = self.dddr.ravel().tolist()
        self._psi = self.psi.ravel().tolist()
        self._psi_width = self.psi.shape[1] if self.psi.ndim == 2 else 1
        self._last = len(r) - 2
        end = np.array(self.lookup(self.s_end).r)
        self.periodic_mismatch = float(np.linalg.norm(end - np.array(self.lookup(self.lap_start).r)))

    def __deepcopy__(self, memo: dict) -> PathTable:
        """A table is read-only after construction: FMU state copies share it."""
        return self

    def __reduce__(self) -> tuple[Any, tuple]:
        """Pickle how to rebuild the table when that is known (:meth:`with_recipe`), else its arrays.

        A table planned from parameters pickles as (recipe, content digest), a few hundred bytes
        instead of megabytes: a serialized FMU state stays small.  Unpickling finds the table in
        this process when it is still alive, or rebuilds it from the recipe (the planner's disk
        cache makes that a file read), and checks the digest, so a restored state continues
        bit-identically or fails loudly.
        """
        recipe = getattr(self, "_recipe", None)
        if recipe is not None:
            return (_restore_table, (recipe[0], recipe[1], self.digest()))
        return (PathTable, (self.ds, self.r, self.dr, self.ddr, self.dddr, self.psi, self.period, self.meta))

    def with_recipe(self, build: Callable[..., PathTable], *args: Any) -> PathTable:
        """Declare that ``build(*args)`` rebuilds this table (``build`` a module-level function)."""
        self._recipe = (build, args)
        _LIVE_TABLES[self.digest()] = self
        return self

    def digest(self) -> str:
        """SHA-256 of the grid and every column: what identifies the table's content."""
        cached = getattr(self, "_digest", None)
        if cached is None:
            h = hashlib.sha256(repr((self.ds, self.period, self.r.shape)).encode())
            for column in (self.r, self.dr, self.ddr, self.dddr, self.psi):
                h.update(np.ascontiguousarray(column, dtype=float).tobytes())
            cached = self._digest = h.hexdigest()
        return cached

    # -- construction -----------------------------------------------------------
    @classmethod
    def from_samples(
        cls, ds: float, r: np.ndarray, dr: np.ndarray, psi: np.ndarray, period: float,
        meta: dict[str, Any] | None = None,
    ) -> PathTable:
        """r'' and r''' by second-order central differences of r' along the grid."""
        ddr = np.gradient(dr, ds, axis=0, edge_order=2)
        dddr = np.gradient(ddr, ds, axis=0, edge_order=2)
        return cls(ds, r, dr, ddr, dddr, psi, period, meta)

    # -- lookup -------------------------------------------------------------------
    def wrap(self, s: float) -> float:
        """The table's s for a run's s (periodic past the end, clamped below 0)."""
        if s > self.s_end:
            return self.lap_start + (s - self.lap_start) % self.period
        if s < 0.0:
            return 0.0
        return s

    def lookup(self, s: float) -> PathPoint:
        """Everything at s (see the module docstring for the interpolation)."""
        s_run = s
        i, t, h00, h10, h01, h11 = self._basis(s)
        if self.dim == 2:
            k = 2 * i
            r0x, r0y, r1x, r1y = self._r[k:k + 4]
            d0x, d0y, d1x, d1y = self._dr[k:k + 4]
            a0x, a0y, a1x, a1y = self._ddr[k:k + 4]
            j0x, j0y, j1x, j1y = self._dddr[k:k + 4]
            r = (h00 * r0x + h10 * d0x + h01 * r1x + h11 * d1x,
                 h00 * r0y + h10 * d0y + h01 * r1y + h11 * d1y)
            dr = (h00 * d0x + h10 * a0x + h01 * d1x + h11 * a1x,
                  h00 * d0y + h10 * a0y + h01 * d1y + h11 * a1y)
            ddr = (h00 * a0x + h10 * j0x + h01 * a1x + h11 * j1x,
                   h00 * a0y + h10 * j0y + h01 * a1y + h11 * j1y)
            dddr = (j0x + t * (j1x - j0x), j0y + t * (j1y - j0y))
        else:
            r, dr, ddr, dddr = self._hermite_3d(i, t, h00, h10, h01, h11)
        u, p, b, kappa, tau, speed = frenet(dr, ddr, dddr)
        w = self._psi_width
        m0, m1 = self._psi[w * i:w * i + 4], self._psi[w * (i + 1):w * (i + 1) + 4]
        return PathPoint(
            s_run, r, dr, ddr, dddr, u, p, b, kappa, tau, speed,
            m0[0] + t * (m1[0] - m0[0]), m0[1] + t * (m1[1] - m0[1]),
            m0[2] + t * (m1[2] - m0[2]), m0[3] + t * (m1[3] - m0[3]),
        )

    # -- the generator's look-ups: parts of lookup(s), the same operations ------------------
    # (the trajectory generator asks 2-4 times per macro step for the frame at some s, and half
    # of those only for the tangent; a full PathPoint costs several times what it needs.  Each
    # method below computes its values as :meth:`lookup` does, bit for bit: tests compare them.)
    def _cell(self, s: float) -> tuple[int, float]:
        """The grid cell i of s and the position t in it."""
        x = self.wrap(s) / self.ds
        i = int(x)
        if i > self._last:
            i = self._last
        return i, x - i

    def _basis(self, s: float) -> tuple[int, float, float, float, float, float]:
        """``(i, t, h00, h10, h01, h11)``: the cell of s and the cubic Hermite basis at t (the
        derivative weights scaled by the grid step)."""
        i, t = self._cell(s)
        h = self.ds
        t2, t3 = t * t, t * t * t
        return (i, t, 2.0 * t3 - 3.0 * t2 + 1.0, (t3 - 2.0 * t2 + t) * h, -2.0 * t3 + 3.0 * t2,
                (t3 - t2) * h)

    def _hermite_3d(self, i: int, t: float, h00: float, h10: float, h01: float, h11: float
                    ) -> tuple[Vec, Vec, Vec, Vec]:
        """``(r, dr, ddr, dddr)`` of a 3-D table in cell i: each from the nodes' value and next
        derivative by the Hermite basis, dddr linear between the nodes."""
        k = 3 * i
        r0, r1 = self._r[k:k + 3], self._r[k + 3:k + 6]
        d0, d1 = self._dr[k:k + 3], self._dr[k + 3:k + 6]
        a0, a1 = self._ddr[k:k + 3], self._ddr[k + 3:k + 6]
        j0, j1 = self._dddr[k:k + 3], self._dddr[k + 3:k + 6]
        rng = range(3)
        r = tuple([h00 * r0[k] + h10 * d0[k] + h01 * r1[k] + h11 * d1[k] for k in rng])
        dr = tuple([h00 * d0[k] + h10 * a0[k] + h01 * d1[k] + h11 * a1[k] for k in rng])
        ddr = tuple([h00 * a0[k] + h10 * j0[k] + h01 * a1[k] + h11 * j1[k] for k in rng])
        dddr = tuple([j0[k] + t * (j1[k] - j0[k]) for k in rng])
        return r, dr, ddr, dddr

    def frame_values(self, s: float) -> tuple[Vec, float, Vec, Vec, Vec, float, float, float]:
        """``(r, |r'|, u, p, b, kappa, tau, d|r'|/ds)`` at s, as :meth:`lookup` gives them (``b`` is
        ``()`` in the plane; ``d|r'|/ds = u . r''``, summed as ``sum`` does, 0 where ``r' = 0``)."""
        i, t, h00, h10, h01, h11 = self._basis(s)
        if self.dim == 2:
            k = 2 * i
            r0x, r0y, r1x, r1y = self._r[k:k + 4]
            d0x, d0y, d1x, d1y = self._dr[k:k + 4]
            a0x, a0y, a1x, a1y = self._ddr[k:k + 4]
            j0x, j0y, j1x, j1y = self._dddr[k:k + 4]
            r = (h00 * r0x + h10 * d0x + h01 * r1x + h11 * d1x,
                 h00 * r0y + h10 * d0y + h01 * r1y + h11 * d1y)
            drx = h00 * d0x + h10 * a0x + h01 * d1x + h11 * a1x
            dry = h00 * d0y + h10 * a0y + h01 * d1y + h11 * a1y
            ddrx = h00 * a0x + h10 * j0x + h01 * a1x + h11 * j1x
            ddry = h00 * a0y + h10 * j0y + h01 * a1y + h11 * j1y
            # frenet() in the plane
            speed = math.hypot(drx, dry)
            ux, uy = drx / speed, dry / speed
            kappa = (drx * ddry - dry * ddrx) / speed**3
            dspeed = 0.0 + ux * ddrx + uy * ddry if speed > 0 else 0.0
            return r, speed, (ux, uy), (-uy, ux), (), kappa, 0.0, dspeed
        r, dr, ddr, dddr = self._hermite_3d(i, t, h00, h10, h01, h11)
        u, p, b, kappa, tau, speed = frenet(dr, ddr, dddr)
        dspeed = 0.0 + u[0] * ddr[0] + u[1] * ddr[1] + u[2] * ddr[2] if speed > 0 else 0.0
        return r, speed, u, p, b or (), kappa, tau or 0.0, dspeed

    def tangent(self, s: float) -> tuple[Vec, float]:
        """``(u, |r'|)`` at s, as :meth:`lookup` gives them."""
        i, t, h00, h10, h01, h11 = self._basis(s)
        if self.dim == 2:
            k = 2 * i
            d0x, d0y, d1x, d1y = self._dr[k:k + 4]
            a0x, a0y, a1x, a1y = self._ddr[k:k + 4]
            drx = h00 * d0x + h10 * a0x + h01 * d1x + h11 * a1x
            dry = h00 * d0y + h10 * a0y + h01 * d1y + h11 * a1y
            speed = math.hypot(drx, dry)
            return (drx / speed, dry / speed), speed
        k = 3 * i
        d0, d1 = self._dr[k:k + 3], self._dr[k + 3:k + 6]
        a0, a1 = self._ddr[k:k + 3], self._ddr[k + 3:k + 6]
        dr = [h00 * d0[k] + h10 * a0[k] + h01 * d1[k] + h11 * a1[k] for k in range(3)]
        speed = math.sqrt(dr[0] * dr[0] + dr[1] * dr[1] + dr[2] * dr[2])
        return (dr[0] / speed, dr[1] / speed, dr[2] / speed), speed

    def measures(self, s: float) -> tuple[float, float, float, float]:
        """``(psi1, psi2, psi3, Psi)`` at s, as :meth:`lookup` gives them."""
        i, t = self._cell(s)
        w = self._psi_width
        m0, m1 = self._psi[w * i:w * i + 4], self._psi[w * (i + 1):w * (i + 1) + 4]
        return (m0[0] + t * (m1[0] - m0[0]), m0[1] + t * (m1[1] - m0[1]),
                m0[2] + t * (m1[2] - m0[2]), m0[3] + t * (m1[3] - m0[3]))

    # -- whole-table views ----------------------------------------------------------
    def frames(self) -> dict[str, np.ndarray]:
        """u, p, b, kappa, tau, speed at every node (arrays)."""
        cols: dict[str, list] = {k: [] for k in ("u", "p", "b", "kappa", "tau", "speed")}
        rows = [[tuple(row) for row in a.tolist()] for a in (self.dr, self.ddr, self.dddr)]
        for dr, ddr, dddr in zip(*rows, strict=True):
            u, p, b, kappa, tau, speed = frenet(dr, ddr, dddr)
            cols["u"].append(u)
            cols["p"].append(p)
            cols["b"].append(b if b is not None else (0.0, 0.0, 1.0))
            cols["kappa"].append(kappa)
            cols["tau"].append(tau)
            cols["speed"].append(speed)
        return {k: np.array(v) for k, v in cols.items()}

    def lap_index(self, s: float) -> int:
        """Which lap of the nominal contour s falls in (0-based)."""
        return int(s // self.period)

    # -- files -------------------------------------------------------------------------
    def columns(self) -> tuple[list[str], np.ndarray]:
        axes = "xyz"[: self.dim]
        names = ["s"]
        blocks = [self.s[:, None]]
        for base, arr in (("r", self.r), ("dr", self.dr), ("ddr", self.ddr), ("dddr", self.dddr)):
            names += [f"{base}_{a}" for a in axes]
            blocks.append(arr)
        fr = self.frames()
        for base in ("u", "p", "b"):
            names += [f"{base}_{a}" for a in "xyz"[: fr[base].shape[1]]]
            blocks.append(fr[base])
        names += ["kappa", "tau", "speed", "psi1", "psi2", "psi3", "Psi"]
        blocks += [fr["kappa"][:, None], fr["tau"][:, None], fr["speed"][:, None], self.psi]
        return names, np.hstack(blocks)

    def to_csv(self, path: str | Path, every: int = 1) -> Path:
        """Write the table (every ``every``-th node; the last lap must stay whole)."""
        path = Path(path)
        names, data = self.columns()
        meta = {**self.meta, "period": self.period, "ds": self.ds * every, "dim": self.dim}
        rows = data[::every]
        with path.open("w") as fh:
            fh.write("# " + json.dumps(meta, sort_keys=True, default=str) + "\n")
            fh.write(",".join(names) + "\n")
            np.savetxt(fh, rows, delimiter=",", fmt="%.17g")
        return path

    @classmethod
    def from_csv(cls, path: str | Path) -> PathTable:
        path = Path(path)
        with path.open() as fh:
            first = fh.readline()
            header = fh.readline()
        if not first.startswith("# "):
            raise ValueError(f"{path}: not a path table (first line must be '# {{json meta}}')")
        meta = json.loads(first[2:])
        names = header.strip().split(",")
        data = np.loadtxt(path, delimiter=",", skiprows=2, ndmin=2)
        col = {n: i for i, n in enumerate(names)}
        dim = int(meta["dim"])
        axes = "xyz"[:dim]

        def block(base: str) -> np.ndarray:
            return data[:, [col[f"{base}_{a}"] for a in axes]]

        psi = data[:, [col[n] for n in ("psi1", "psi2", "psi3", "Psi")]]
        return cls(float(meta["ds"]), block("r"), block("dr"), block("ddr"), block("dddr"), psi,
                   float(meta["period"]), meta)

    def save_npz(self, path: str | Path) -> None:
        np.savez(path, ds=self.ds, r=self.r, dr=self.dr, ddr=self.ddr, dddr=self.dddr, psi=self.psi,
                 period=self.period, meta=json.dumps(self.meta, default=str))

    @classmethod
    def load_npz(cls, path: str | Path) -> PathTable:
        with np.load(path) as z:
            return cls(float(z["ds"]), z["r"], z["dr"], z["ddr"], z["dddr"], z["psi"], float(z["period"]),
                       json.loads(str(z["meta"])))


#: tables with a recipe that are alive in this process, by content digest (restores reuse them)
_LIVE_TABLES: weakref.WeakValueDictionary[str, PathTable] = weakref.WeakValueDictionary()


def _restore_table(build: Callable[..., PathTable], args: tuple, digest: str) -> PathTable:
    """Unpickle a table pickled by recipe: the live one, or ``build(*args)`` if it is the same."""
    table = _LIVE_TABLES.get(digest)
    if table is None:
        table = build(*args)
        if table.digest() != digest:
            raise ValueError("the path table this state was saved with cannot be rebuilt: its recipe now "
                             "gives another table (planner code, parameters or the path_table file changed)")
    return table


@functools.cache
def _source_fingerprint() -> str:
    """Hash of the planner's sources; "" when they cannot be read (then nothing is cached)."""
    here = Path(__file__).parent
    digest = hashlib.sha256()
    try:
        for name in ("arms.py", "planner.py", "path_table.py", "scenarios.py"):
            digest.update((here / name).read_bytes())
    except OSError:
        return ""
    return digest.hexdigest()


# read once at import: FMUs sharing one interpreter (our master and libcosim in one process) reuse
# this module after the first FMU's extraction folder, where its files live, was deleted
_source_fingerprint()


def planning_key(arm: PlanarArm2 | ElbowArm3, scenario: Scenario, s_end: float | None, ds: float) -> str:
    """Hash of every planning input and of the planner's code."""
    text = repr((repr(arm), scenario.planning_key(), s_end, ds, _source_fingerprint()))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def cache_dir() -> Path | None:
    """The table cache folder, or None when there is none (no $HAPTIC_COSIM_CACHE, no home)."""
    configured = os.environ.get("HAPTIC_COSIM_CACHE")
    if configured:
        return Path(configured)
    try:
        return Path.home() / DEFAULT_CACHE_SUBDIR
    except (RuntimeError, KeyError, OSError):  # an FMU host with no home directory
        return None


_ARRAYS = ("r", "dr", "ddr", "dddr", "psi")
_log = logging.getLogger("haptic_cosim.path_table")


def entry_checksum(key: str, ds: float, period: float, arrays: dict[str, np.ndarray], meta: str) -> str:
    """SHA-256 over a cache entry's key and content (the arrays' bytes, ds, period, meta)."""
    digest = hashlib.sha256()
    digest.update(key.encode())
    digest.update(np.float64(ds).tobytes() + np.float64(period).tobytes())
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name], dtype="<f8")
        digest.update(name.encode() + repr(a.shape).encode() + a.tobytes())
    digest.update(meta.encode())
    return digest.hexdigest()


def save_cache_entry(path: Path, table: PathTable, key: str) -> None:
    """Write ``table`` as the cache entry ``path`` (with its key and checksum; atomic rename)."""
    arrays = {name: getattr(table, name) for name in _ARRAYS}
    meta = json.dumps(table.meta, default=str)
    checksum = entry_checksum(key, table.ds, table.period, arrays, meta)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
        np.savez(tmp, ds=table.ds, period=table.period, meta=meta, key=key, checksum=checksum, **arrays)
        os.replace(tmp, path)
    except OSError:
        pass  # a cache that cannot be written only costs planning time


def load_cache_entry(path: Path, key: str) -> PathTable | None:
    """The table in the cache entry ``path`` if it verifies (its key is ``key``, its checksum matches
    its content, every number is finite); else None, the entry is removed and a warning logged."""
    try:
        with np.load(path, allow_pickle=False) as z:
            stored_key, stored_sum = str(z["key"]), str(z["checksum"])
            ds, period, meta = float(z["ds"]), float(z["period"]), str(z["meta"])
            arrays = {name: np.array(z[name], dtype=float) for name in _ARRAYS}
        if stored_key != key:
            problem = "it belongs to another planning key"
        elif stored_sum != entry_checksum(key, ds, period, arrays, meta):
            problem = "its checksum does not match its content (altered or damaged)"
        elif not all(np.isfinite(a).all() for a in arrays.values()) or not math.isfinite(ds + period):
            problem = "it holds non-finite numbers"
        else:
            return PathTable(ds, arrays["r"], arrays["dr"], arrays["ddr"], arrays["dddr"], arrays["psi"],
                             period, json.loads(meta))
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as exc:
        problem = f"it cannot be read ({type(exc).__name__}: {exc})"
    _log.warning("path-table cache entry %s discarded: %s; planning again", path, problem)
    try:
        path.unlink()
    except OSError:
        pass
    return None
