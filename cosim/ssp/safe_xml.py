"""Parse SSP XML files safely: no DTDs, no entities, no network.

lxml is told not to resolve entities, load DTDs or touch the network, and a
document that declares a DOCTYPE at all (the carrier of XXE and billion-laughs
attacks) is refused with an :class:`~cosim.errors.InputError` naming the file.
"""

from __future__ import annotations

from pathlib import Path

from lxml import etree

from ..errors import InputError

NS = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
    "osp": "https://opensimulationplatform.com/SSP/OSPAnnotations",
}

MAX_XML_BYTES = 64 * 1024**2


def q(prefix: str, tag: str) -> str:
    """Clark notation ``{namespace}tag`` for ``prefix:tag``."""
    return f"{{{NS[prefix]}}}{tag}"


def local(tag: object) -> str:
    """Tag without its namespace (``ssd:Component`` -> ``Component``)."""
    text = str(tag)
    return text.rsplit("}", 1)[-1]


def prefixed(element: etree._Element) -> str:
    """``ssd:Component``-style name of an element, for messages."""
    tag = str(element.tag)
    if tag.startswith("{"):
        uri, name = tag[1:].split("}", 1)
        for prefix, ns in NS.items():
            if ns == uri:
                return f"{prefix}:{name}"
        return name
    return tag


def describe(element: etree._Element) -> str:
    """``<ssd:Component name="x"> (line 12)`` for error messages."""
    name = element.get("name")
    label = f"<{prefixed(element)}" + (f' name="{name}"' if name is not None else "") + ">"
    line = getattr(element, "sourceline", None)
    return f"{label} (line {line})" if line else label


def parse_xml(path: Path, data: bytes | None = None, label: str | None = None) -> etree._Element:
    """Root element of the XML file ``path`` (or of ``data``), parsed safely.

    ``label`` names the file in messages (e.g. ``system.ssp/SystemStructure.ssd``
    rather than the temporary extraction path).
    """
    name = label or str(path)
    if data is None:
        try:
            size = path.stat().st_size
        except OSError as exc:
            raise InputError(f"{name}: cannot read ({exc.strerror})") from None
        if size > MAX_XML_BYTES:
            raise InputError(f"{name}: XML file too large ({size} bytes)")
        data = path.read_bytes()
    if b"<!DOCTYPE" in data or b"<!ENTITY" in data:
        raise InputError(f"{name}: DOCTYPE/ENTITY declarations are not allowed in SSP files (refused)")
    parser = etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
        huge_tree=False, remove_comments=True,
    )
    try:
        root = etree.fromstring(data, parser=parser, base_url=None)
    except etree.XMLSyntaxError as exc:
        raise InputError(f"{name}: malformed XML: {exc}") from None
    if root.getroottree().docinfo.doctype:
        raise InputError(f"{name}: DOCTYPE declarations are not allowed in SSP files (refused)")
    return root
