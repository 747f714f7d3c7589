"""``cosim report``: figures say their system and units; results of another system are refused."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from cosim.report import sbw as sbw_report

# the parameter each estimate stands for, and its unit (spec section 5: phi_1, phi_2)
PHI1_UNITS = ["N.m.s/rad", "N.m/rad", "N.m", "1", "kg.m2"]
PHI2_UNITS = ["N.m.s/rad", "N.m/rad", "N.m", "1", "1", "N.m.s/rad", "N.m/rad", "N.m", "1", "kg.m2"]


class _Results(SimpleNamespace):
    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: str) -> bool:
        return name in self.columns


def test_estimate_panels_carry_the_units_of_their_parameters(tmp_path: Path, monkeypatch) -> None:
    import matplotlib.figure

    t = np.linspace(0.0, 5.0, 501)
    columns: dict[str, np.ndarray] = {}
    units: dict[str, str] = {"time": "s"}
    for prefix, unit_list in (("mrac.phi1_hat", PHI1_UNITS), ("mrac.phi2_hat", PHI2_UNITS)):
        for i, unit in enumerate(unit_list, start=1):
            columns[f"{prefix}[{i}]"] = np.tanh(t) * i
            units[f"{prefix}[{i}]"] = unit
    labels: dict[str, list[tuple[str, str]]] = {}

    def record(fig, path, *args, **kwargs):
        labels[Path(path).name] = [(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes if ax.get_visible()]
        Path(path).write_bytes(b"")  # rendering is matplotlib's business (and slow)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", record)
    results = _Results(time=t, columns=columns, units=units)
    written = sbw_report.make_figures(results, SimpleNamespace(name="sbw_test"), tmp_path)
    assert {p.name for p in written} == {"phi1_hat.png", "phi2_hat.png"}
    assert [y for _, y in labels["phi1_hat.png"]] == [f"[{u}]" for u in PHI1_UNITS]
    assert [y for _, y in labels["phi2_hat.png"]] == [f"[{u}]" for u in PHI2_UNITS]
    # the time axis is labelled on the bottom row of each figure
    assert [x for x, _ in labels["phi1_hat.png"]] == ["time [s]"] * 5
    assert [x for x, _ in labels["phi2_hat.png"]] == [""] * 5 + ["time [s]"] * 5



def test_report_of_another_systems_results_is_an_input_error(tmp_path: Path, capsys) -> None:
    from ssp_factory import msd_ssp

    from cosim.cli import main

    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.1)
    foreign = tmp_path / "rehab.csv"
    foreign.write_text("time,arm_plant.x[1]\n0,1\n0.001,1\n")
    # it used to write no figure and exit 0 without a word
    assert main(["report", str(ssp), "--results", str(foreign), "-o", str(tmp_path / "fig")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"cosim report: error: {foreign}: no column of msd's components (mass, spring): "
                   "the results of another system?")


def test_rehab_figures_name_their_system(tmp_path: Path, monkeypatch) -> None:
    import matplotlib.figure

    from cosim.report import rehab as rehab_report

    t = np.linspace(0.0, 1.0, 101)
    columns = {"rehab_controller.e_1[1]": 0.1 * t, "rehab_controller.e_1[2]": -0.2 * t,
               "rehab_controller.e_1[3]": 0.0 * t}
    titles = {}

    def record(fig, path, *args, **kwargs):
        titles[Path(path).name] = fig.axes[0].get_title()
        Path(path).write_bytes(b"")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", record)
    results = _Results(time=t, columns=columns, units={})
    results.names = list(columns)
    written = rehab_report.make_figures(results, SimpleNamespace(name="rehab_2link"), tmp_path)
    # the 2-link and 3-link figures had the same titles, without the system's name
    assert [p.name for p in written] == ["e1.png"]
    assert titles["e1.png"] == "rehab_2link: tracking error (dotted: laps of the planned contour)"
