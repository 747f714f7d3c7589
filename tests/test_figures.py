"""Every figure the project makes has a title, axis labels with units, and legends that hide no line.

The figures are made by the real code paths (``cosim report`` of both systems, ``cosim plan`` of
both arms, ``cosim plot``, ``cosim sweep plot`` as heat map and scatter, the validation plots),
on short runs; each figure is checked on its matplotlib objects at the moment it is saved:

* a title (the figure's suptitle or an axes title);
* every axes that shows data has an x label (its own or, for stacked panels sharing x, the one
  of a sibling) and a y label (a 3-D axes also a z label), each with a unit in brackets
  (``[rad]``, ``[1]`` for a pure number); so does every colour bar;
* no axis label runs into another axes (its frame, tick labels or labels);
* no point of any data line (sampled along its segments, in display coordinates) lies inside a
  legend drawn in the axes;
* text written on a heat map's cells contrasts with the cell (WCAG contrast ratio >= 3);
* no text in an axes overlaps another or a data line, and no legend covers an axis label or a title;
* every line a legend lists can be seen: no later line of at least its width runs within a pixel of
  all its points (three coinciding curves show as one);
* a panel whose curves are all flat says so ("never moved", "constant"): not a blank-looking plot.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.collections import QuadMesh  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

UNIT = re.compile(r"\[[^\]]+\]")


def _luminance(rgba) -> float:
    def channel(c: float) -> float:
        return c / 12.92 if c <= 0.03928 else ((c + 0.055) / 1.055) ** 2.4
    r, g, b = (channel(float(c)) for c in rgba[:3])
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def _contrast(a, b) -> float:
    la, lb = sorted((_luminance(a), _luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


def _has_data(ax: Axes) -> bool:
    return bool(ax.lines or ax.collections or ax.images or ax.patches)


def _line_points(line: Line2D) -> np.ndarray:
    """The line's vertices and points along its segments, in display coordinates."""
    xy = line.get_transform().transform(np.column_stack([line.get_xdata(), line.get_ydata()]).astype(float))
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    if len(xy) < 2 or line.get_linestyle() in ("None", "none", " ", ""):
        return xy
    if len(xy) > 4000:  # a long trace: its vertices are dense enough
        return xy
    t = np.linspace(0.0, 1.0, 12)[:, None, None]
    along = xy[:-1][None] * (1 - t) + xy[1:][None] * t
    return np.concatenate([xy, along.reshape(-1, 2)])


def figure_problems(fig: Figure, name: str) -> list[str]:
    problems: list[str] = []
    titles = [fig._suptitle.get_text() if fig._suptitle is not None else ""]
    titles += [ax.get_title(loc) for ax in fig.axes for loc in ("center", "left", "right")]
    if not any(t.strip() for t in titles):
        problems.append(f"{name}: no title")
    renderer = fig.canvas.get_renderer()
    problems += _label_collisions(fig, renderer, name)
    problems += _text_overlaps(fig, renderer, name)
    problems += _flat_panels(fig, name)
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        where = f"{name}: axes {ax.get_title() or ax.get_ylabel() or id(ax)!r}"
        colorbar = getattr(ax, "_colorbar", None)
        if colorbar is not None:
            label = ax.get_ylabel() or ax.get_xlabel()
            if not UNIT.search(label):
                problems.append(f"{where}: colour bar label {label!r} has no unit")
            continue
        if not _has_data(ax):
            continue
        xlabel = ax.get_xlabel() or next((s.get_xlabel() for s in ax.get_shared_x_axes().get_siblings(ax)
                                          if s.get_xlabel()), "")
        labels = {"x": xlabel, "y": ax.get_ylabel()}
        if hasattr(ax, "get_zlabel"):
            labels["z"] = ax.get_zlabel()
        for axis, label in labels.items():
            if not UNIT.search(label or ""):
                problems.append(f"{where}: {axis} label {label!r} has no unit")
        legend = ax.get_legend()
        if legend is not None and not hasattr(ax, "get_zlabel"):
            problems += _hidden_lines(ax, fig.dpi, where)
            box = legend.get_window_extent(renderer)
            for line in ax.lines:
                points = _line_points(line)
                inside = ((points[:, 0] > box.x0) & (points[:, 0] < box.x1)
                          & (points[:, 1] > box.y0) & (points[:, 1] < box.y1))
                if inside.any():
                    problems.append(f"{where}: the legend covers the line {line.get_label()!r}")
        meshes = [c for c in ax.collections if isinstance(c, QuadMesh)]
        for mesh in meshes:
            coords = mesh.get_coordinates()  # (rows + 1, cols + 1, 2) cell corners
            values = np.asarray(mesh.get_array()).reshape(coords.shape[0] - 1, coords.shape[1] - 1)
            for text in ax.texts:
                x, y = text.get_position()
                cols = np.searchsorted(coords[0, :, 0], x) - 1
                rows = np.searchsorted(coords[:, 0, 1], y) - 1
                if 0 <= rows < values.shape[0] and 0 <= cols < values.shape[1]:
                    cell = mesh.cmap(mesh.norm(values[rows, cols]))
                    ratio = _contrast(cell, matplotlib.colors.to_rgba(text.get_color()))
                    if ratio < 3.0:
                        problems.append(f"{where}: text {text.get_text()!r} contrast {ratio:.1f} on its cell")
    return problems


def _solid(line: Line2D) -> bool:
    return line.get_linestyle() in ("-", "solid")


def _hidden_lines(ax: Axes, dpi: float, where: str) -> list[str]:
    """Lines the legend lists that a later line (drawn over them, at least as wide, solid, opaque)
    covers entirely: every point of the line within half the width difference (and a pixel) of it."""
    from scipy.spatial import cKDTree

    listed = {t.get_text() for t in ax.get_legend().get_texts()}
    lines = [line for line in ax.lines if line.get_visible() and line.get_label() in listed
             and len(line.get_xdata()) > 2]
    drawn = sorted(lines, key=lambda line: (line.get_zorder(), ax.lines.index(line)))
    found = []
    for i, under in enumerate(drawn):
        points = _line_points(under)
        if not len(points):
            continue
        for over in drawn[i + 1:]:
            if not _solid(over) or (over.get_alpha() or 1.0) < 0.7:
                continue
            spare = (over.get_linewidth() - under.get_linewidth()) * dpi / 72 / 2
            if spare < 0 and _solid(under):
                continue  # the line under is wider: it shows on both sides
            distance, _ = cKDTree(_line_points(over)).query(points)
            if distance.max() <= max(spare, 0.0) + 1.0:
                found.append(f"{where}: the line {under.get_label()!r} is hidden under {over.get_label()!r} "
                             "(the legend lists a line nobody can see)")
                break
    return found


def _text_overlaps(fig: Figure, renderer, name: str) -> list[str]:
    """Texts in an axes overlapping each other or the axes' data lines; legends over labels or titles."""
    found = []
    labels = [t for ax in fig.axes if ax.get_visible()
              for t in (ax.xaxis.label, ax.yaxis.label, ax.title, ax._left_title, ax._right_title)
              if t.get_text() and t.get_visible()]
    if fig._suptitle is not None and fig._suptitle.get_text():
        labels.append(fig._suptitle)
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        texts = [t for t in ax.texts if t.get_visible() and t.get_text().strip()]
        boxes = [t.get_window_extent(renderer) for t in texts]
        for i, (text, box) in enumerate(zip(texts, boxes, strict=True)):
            for other, other_box in zip(texts[i + 1:], boxes[i + 1:], strict=True):
                if box.overlaps(other_box):
                    found.append(f"{name}: text {text.get_text()!r} overlaps text {other.get_text()!r}")
            if hasattr(ax, "get_zlabel"):
                continue
            for line in ax.lines:
                points = _line_points(line)
                if len(points) and ((points[:, 0] > box.x0) & (points[:, 0] < box.x1)
                                    & (points[:, 1] > box.y0) & (points[:, 1] < box.y1)).any():
                    found.append(f"{name}: text {text.get_text()!r} lies over the line {line.get_label()!r}")
        legend = ax.get_legend()
        if legend is not None:
            box = legend.get_window_extent(renderer)
            for label in labels:
                if box.overlaps(label.get_window_extent(renderer)):
                    found.append(f"{name}: a legend covers the label {label.get_text()!r}")
    return found


def _flat_panels(fig: Figure, name: str) -> list[str]:
    """A panel whose every data line is constant must say so, in its title, a text or the figure's
    title ("never moved" / "constant")."""
    said = " ".join([fig._suptitle.get_text() if fig._suptitle is not None else ""])
    found = []
    for ax in fig.axes:
        curves = [np.asarray(line.get_ydata(), float) for line in ax.lines if len(line.get_ydata()) > 2]
        if not ax.get_visible() or not curves or hasattr(ax, "get_zlabel"):
            continue
        if all(np.ptp(c[np.isfinite(c)]) == 0.0 for c in curves if np.isfinite(c).any()):
            text = " ".join([said, *(ax.get_title(loc) for loc in ("center", "left", "right")),
                             *(t.get_text() for t in ax.texts)])
            if "never moved" not in text and "constant" not in text:
                found.append(f"{name}: axes {ax.get_title() or ax.get_ylabel()!r}: every curve is flat "
                             "and nothing says so")
    return found


def _label_collisions(fig: Figure, renderer, name: str) -> list[str]:
    """Axis labels that run into another axes (its frame, ticks or labels: the 3-D z label into the
    panel beside it)."""
    axes = [ax for ax in fig.axes if ax.get_visible()]
    labels = []
    for ax in axes:
        texts = [ax.xaxis.label, ax.yaxis.label] + ([ax.zaxis.label] if hasattr(ax, "zaxis") else [])
        # with a margin of 6 pixels: a label touching a neighbour reads as one with it
        labels += [(ax, t, t.get_window_extent(renderer).padded(6)) for t in texts
                   if t.get_text() and t.get_visible()]
    found = []
    for ax, text, box in labels:
        for other in axes:
            if other is not ax and getattr(other, "_colorbar", None) is None \
                    and box.overlaps(other.get_tightbbox(renderer)):
                found.append(f"{name}: label {text.get_text()!r} runs into another axes")
        for other_ax, other_text, other_box in labels:
            if other_ax is not ax and box.overlaps(other_box):
                found.append(f"{name}: label {text.get_text()!r} overlaps {other_text.get_text()!r}")
    return found


@pytest.fixture
def checked(monkeypatch: pytest.MonkeyPatch):
    """Records the problems of every figure saved while the test runs."""
    found: dict[str, list[str]] = {}
    original = Figure.savefig

    def savefig(self: Figure, fname, *args, **kwargs):
        result = original(self, fname, *args, **kwargs)  # lays the figure out, as it is saved
        found[Path(str(fname)).name] = figure_problems(self, Path(str(fname)).name)
        return result

    monkeypatch.setattr(Figure, "savefig", savefig)
    return found


def _assert_clean(found: dict[str, list[str]], expected: set[str]) -> None:
    assert expected <= set(found), f"figures not made: {sorted(expected - set(found))}"
    problems = [p for name in sorted(found) for p in found[name]]
    assert not problems, "\n".join(problems)


def test_the_checks_catch_what_they_should(checked, tmp_path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1], label="a")
    ax.axhline(0.9, label="limit")
    ax.set_xlabel("time")
    ax.legend(loc="upper left")
    fig.savefig(tmp_path / "bad.png")
    plt.close(fig)
    problems = checked["bad.png"]
    assert any("no title" in p for p in problems)
    assert any("x label 'time' has no unit" in p for p in problems)
    assert any("y label '' has no unit" in p for p in problems)
    assert any("covers the line 'limit'" in p for p in problems)
    fig, ax = plt.subplots()
    mesh = ax.pcolormesh([0, 1, 2], [0, 1], [[0.0, 1.0]], cmap="viridis")
    ax.text(1.5, 0.5, "9.9", color="w")  # white on the yellow end of viridis
    fig.colorbar(mesh, ax=ax, label="metric")
    ax.set(title="t", xlabel="a [1]", ylabel="b [1]")
    fig.savefig(tmp_path / "heat.png")
    plt.close(fig)
    assert any("contrast" in p for p in checked["heat.png"])
    assert any("colour bar label 'metric'" in p for p in checked["heat.png"])
    # three curves on one another, two labels on one another and on a line, a legend over the
    # x label, a flat panel that does not say so
    fig, (ax, flat) = plt.subplots(2, 1, figsize=(6, 5))
    t = np.linspace(0.0, 1.0, 200)
    for label in ("target", "plant 1", "plant 2"):
        ax.plot(t, np.sin(3 * t) + 1e-6 * len(label), label=label)
    ax.text(0.5, np.sin(1.5), "t=0.50s")
    ax.text(0.5, np.sin(1.5), "t=0.51s")
    ax.set(title="angles", xlabel="time [s]", ylabel="angle [rad]")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.02))
    flat.plot(t, 0 * t)
    flat.set(title="estimate", xlabel="time [s]", ylabel="phi [1]")
    fig.tight_layout()
    fig.savefig(tmp_path / "coinciding.png")
    plt.close(fig)
    problems = checked["coinciding.png"]
    assert any("'target' is hidden under 'plant 1'" in p for p in problems), problems
    assert any("'plant 1' is hidden under 'plant 2'" in p for p in problems), problems
    assert any("'t=0.50s' overlaps text 't=0.51s'" in p for p in problems), problems
    assert any("lies over the line" in p for p in problems), problems
    assert any("a legend covers the label 'time [s]'" in p for p in problems), problems
    assert any("every curve is flat" in p for p in problems), problems


def test_report_figures_of_both_systems(checked, tmp_path: Path) -> None:
    from cosim.cli import main

    assert main(["report", "sbw_circle.ssp", "--stop-time", "1.5", "-o", str(tmp_path / "sbw")]) == 0
    for system in ("rehab_2link.ssp", "rehab_3link.ssp"):
        assert main(["report", system, "--stop-time", "0.4", "-o", str(tmp_path / system)]) == 0
    _assert_clean(checked, {"driver_torque.png", "tracking.png", "e1.png", "e2.png", "T1.png", "T2.png",
                            "phi1_hat.png", "phi2_hat.png", "measures_along_s.png", "measures_along_run.png",
                            "workspace.png", "torques.png", "passivity.png"})


def test_plan_figures_of_both_arms(checked, tmp_path: Path) -> None:
    from cosim.cli import main

    for arm in ("2link", "3link"):
        assert main(["plan", "--arm", arm, "-o", str(tmp_path / f"{arm}.csv"),
                     "--png", str(tmp_path / f"plan_{arm}.png")]) == 0
    _assert_clean(checked, {"plan_2link.png", "plan_3link.png"})


def test_plot_sweep_plot_and_validation_figures(checked, tmp_path: Path) -> None:
    from cosim.cli import main

    csv_path = tmp_path / "run.csv"
    assert main(["run", "sbw_circle.ssp", "--stop-time", "0.5", "--quiet", "--no-metrics",
                 "-o", str(csv_path)]) == 0
    assert main(["plot", str(csv_path), "-y", "mrac.e_*", "-y", "sbw_plant.theta*", "-y", "mrac.T_*",
                 "-o", str(tmp_path / "plot.png")]) == 0
    # a sweep's results file (as cosim sweep writes it), a 3 x 3 grid with one failed run
    results = tmp_path / "sweep.csv"
    with results.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["run", "sbw_reference.boost_scale", "sbw_reference.Ksc", "status",
                         "sbw.e1_max_after_1s", "theta_sw_final_deg", "wall_time_s"])
        run = 0
        for boost in (0.5, 1.0, 1.5):
            for ksc in (20.0, 40.0, 60.0):
                writer.writerow([run, boost, ksc, "ok", 1e-5 * (1 + boost), 5 + 3 * boost - ksc / 20, 1.0])
                run += 1
        writer.writerow([run, 2.0, 40.0, "FMU error", "", "", 0.1])
    units = {"sbw_reference.boost_scale": "1", "sbw_reference.Ksc": "N.m/rad", "theta_sw_final_deg": "deg"}
    (tmp_path / "sweep.csv.sweep.json").write_text(json.dumps({"units": units}))
    assert main(["sweep", "plot", str(results), "--x", "sbw_reference.boost_scale",
                 "--y", "sbw_reference.Ksc", "--metric", "theta_sw_final_deg",
                 "-o", str(tmp_path / "heat.png")]) == 0
    assert main(["sweep", "plot", str(results), "--x", "sbw_reference.boost_scale",
                 "--metric", "sbw.e1_max_after_1s", "-o", str(tmp_path / "scatter.png")]) == 0
    assert main(["validate", "carsim_aligning_torque", "-o", str(tmp_path / "validate")]) == 0
    _assert_clean(checked, {"plot.png", "heat.png", "scatter.png", "carsim_aligning_torque_tau_road.png"})


def test_sweep_metric_units_come_from_the_expression() -> None:
    from cosim.sweep.expressions import Expression

    units = {"sbw_reference.theta_sw": "rad", "mrac.e_1": "rad", "mrac.T_2": "N.m"}.get
    unit = lambda text: Expression("m", text).unit(lambda n: units(n, ""))  # noqa: E731
    assert unit("last(sbw_reference.theta_sw) * 180 / pi") == "deg"
    assert unit("max(abs(mrac.e_1[time > 1]))") == "rad"
    assert unit("rms(mrac.T_2) - min(mrac.T_2)") == "N.m"
    assert unit("max(mrac.e_1) * 2") is None  # a scaled unit is not guessed
    assert unit("mrac.e_1 / mrac.T_2") is None
    assert unit("max(no.such)") is None
