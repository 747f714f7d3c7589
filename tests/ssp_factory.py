"""Build engine-test FMUs and hand-written SSP archives (independent of ``cosim.ssp.writer``).

The SSDs here are written by hand, the way a third-party tool would, so the
reader is tested against plain SSP 1.0 and not only against our own writer.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
TEST_UNITS = ROOT / "tests" / "units"
BUILD = ROOT / "build" / "test_units"

SSD_NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
          'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
          'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
          'xmlns:osp="https://opensimulationplatform.com/SSP/OSPAnnotations"')
SSV_NS = ('xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
          'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"')


def fmu(unit: str) -> Path:
    """Path of the built engine-test unit ``unit`` (built on first use, cached by content hash)."""
    from cosim.export.fmu_build import build_unit

    return build_unit(TEST_UNITS / unit, BUILD)


def connector(name: str, kind: str, vtype: str = "Real", unit: str | None = None) -> str:
    unit_attr = f' unit="{unit}"' if unit else ""
    return f'<ssd:Connector name="{name}" kind="{kind}"><ssc:{vtype}{unit_attr}/></ssd:Connector>'


def parameter_set(name: str, values: dict[str, Any]) -> str:
    rows = []
    for pname, value in values.items():
        if isinstance(value, bool):
            text = str(value).lower()
            rows.append(f'<ssv:Parameter name="{pname}"><ssv:Boolean value="{text}"/></ssv:Parameter>')
        elif isinstance(value, int):
            rows.append(f'<ssv:Parameter name="{pname}"><ssv:Integer value="{value}"/></ssv:Parameter>')
        elif isinstance(value, float):
            rows.append(f'<ssv:Parameter name="{pname}"><ssv:Real value="{value!r}"/></ssv:Parameter>')
        else:
            rows.append(f'<ssv:Parameter name="{pname}"><ssv:String value="{value}"/></ssv:Parameter>')
    return (f'<ssv:ParameterSet version="1.0" name="{name}" {SSV_NS}><ssv:Parameters>'
            + "".join(rows) + "</ssv:Parameters></ssv:ParameterSet>")


def component(name: str, unit: str, connectors: list[str], bindings: str = "", extra: str = "") -> str:
    return (f'<ssd:Component name="{name}" type="application/x-fmu-sharedlibrary" '
            f'source="resources/{unit}.fmu">'
            f'<ssd:Connectors>{"".join(connectors)}</ssd:Connectors>{bindings}{extra}</ssd:Component>')


def connection(start: str, end: str, factor: float | None = None, offset: float | None = None,
               suppress_units: bool = False) -> str:
    se, sc = start.split(".", 1)
    ee, ec = end.split(".", 1)
    inner = ""
    if factor is not None or offset is not None:
        inner = (f'<ssc:LinearTransformation factor="{factor if factor is not None else 1.0!r}" '
                 f'offset="{offset if offset is not None else 0.0!r}"/>')
    suppress = ' suppressUnitConversion="true"' if suppress_units else ""
    return (f'<ssd:Connection startElement="{se}" startConnector="{sc}" endElement="{ee}" '
            f'endConnector="{ec}"{suppress}>{inner}</ssd:Connection>')


def ssd(name: str, elements: list[str], connections: list[str], stop: float = 1.0, step: float = 0.01,
        system_extra: str = "", head_extra: str = "") -> str:
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<ssd:SystemStructureDescription version="1.0" name="{name}" {SSD_NS}>{head_extra}'
            f'<ssd:System name="{name}"><ssd:Elements>{"".join(elements)}</ssd:Elements>'
            f'<ssd:Connections>{"".join(connections)}</ssd:Connections>{system_extra}</ssd:System>'
            f'<ssd:DefaultExperiment startTime="0.0" stopTime="{stop!r}"><ssd:Annotations>'
            f'<ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>'
            f'<osp:FixedStepAlgorithm baseStepSize="{step!r}"/></osp:Algorithm></ssc:Annotation>'
            f'</ssd:Annotations></ssd:DefaultExperiment></ssd:SystemStructureDescription>\n')


def write_ssp(dest: Path, ssd_text: str, units: list[str],
              extra: dict[str, bytes | str] | None = None) -> Path:
    """Zip ``SystemStructure.ssd``, ``resources/<unit>.fmu`` for each unit, and ``extra`` members."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", ssd_text)
        for unit in units:
            zf.write(fmu(unit), f"resources/{unit}.fmu")
        for name, data in (extra or {}).items():
            zf.writestr(name, data)
    return dest


MASS_CONNECTORS = [connector("F", "input", unit="N"), connector("x", "output", unit="m"),
                   connector("v", "output", unit="m/s"), connector("x0", "parameter", unit="m"),
                   connector("m", "parameter", unit="kg")]
SPRING_CONNECTORS = [connector("x", "input", unit="m"), connector("v", "input", unit="m/s"),
                     connector("F", "output", unit="N"), connector("k", "parameter", unit="N/m"),
                     connector("c", "parameter", unit="N.s/m")]
MSD_CONNECTIONS = [connection("mass.x", "spring.x"), connection("mass.v", "spring.v"),
                   connection("spring.F", "mass.F")]


def msd_ssd(stop: float = 5.0, step: float = 0.01, mass_bindings: str = "", spring_bindings: str = "",
            connections: list[str] | None = None) -> str:
    """The mass-spring-damper split into two FMUs, coupled by force and position/velocity."""
    return ssd("msd", [component("mass", "engine_mass", MASS_CONNECTORS, mass_bindings),
                       component("spring", "engine_spring", SPRING_CONNECTORS, spring_bindings)],
               MSD_CONNECTIONS if connections is None else connections, stop, step)


def msd_ssp(dest: Path, **kw: Any) -> Path:
    return write_ssp(dest, msd_ssd(**kw), ["engine_mass", "engine_spring"])


def inline_binding(pset: str) -> str:
    return f"<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>{pset}</ssd:ParameterValues>" \
           "</ssd:ParameterBinding></ssd:ParameterBindings>"
