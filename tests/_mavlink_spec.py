"""The MAVLink definitions as the oracle of the protocol tests: pymavlink's own common.xml.

Parameter indices, enum values and field descriptions are read from the XML at test time,
so a test that puts "System ID" into a command puts it where common.xml says it goes, not
where steadyaim thinks it goes.
"""

from __future__ import annotations

import functools
import math
import os
import xml.etree.ElementTree as ET

import pymavlink

NAN = float("nan")


def _xml_path() -> str:
    base = os.path.dirname(pymavlink.__file__)
    for rel in ("message_definitions/v1.0/common.xml", "dialects/v20/common.xml"):
        p = os.path.join(base, rel)
        if os.path.exists(p):
            return p
    raise FileNotFoundError("pymavlink's common.xml not found")


@functools.lru_cache(maxsize=1)
def _root():
    return ET.parse(_xml_path()).getroot()


@functools.cache
def enum(name: str) -> dict:
    """``{entry name: value}`` of an enum of common.xml."""
    for e in _root().iter("enum"):
        if e.get("name") == name:
            return {x.get("name"): int(x.get("value")) for x in e.findall("entry")}
    raise KeyError(name)


def _command(name: str):
    for e in _root().iter("enum"):
        if e.get("name") == "MAV_CMD":
            for x in e.findall("entry"):
                if x.get("name") == name:
                    return x
    raise KeyError(name)


def command_id(name: str) -> int:
    return int(_command(name).get("value"))


def param_index(command: str, what: str) -> int:
    """1-based index of the parameter of ``command`` whose label (or, without a label, the
    description) starts with ``what`` (case-insensitive)."""
    w = what.lower()
    hits = []
    for p in _command(command).findall("param"):
        label = (p.get("label") or "").lower()
        text = (p.text or "").strip().lower()
        if label.startswith(w) or (not label and text.startswith(w)):
            hits.append(int(p.get("index")))
    if len(hits) != 1:
        raise KeyError(f"{command}: {what!r} matches params {hits}")
    return hits[0]


def params(command: str, default=0.0, **by_label) -> list:
    """The 7 parameters of ``command``: ``by_label`` keys are label prefixes with ``_`` for
    spaces and ``__`` for ``": "`` (``Gimbal_device_ID=154``, ``WIP__alt=10``), placed at
    common.xml's indices."""
    p = [default] * 7
    for k, v in by_label.items():
        p[param_index(command, k.replace("__", ": ").replace("_", " ")) - 1] = v
    return p


def field_doc(message: str, field: str) -> str:
    for m in _root().iter("message"):
        if m.get("name") == message:
            for f in m.findall("field"):
                if f.get("name") == field:
                    return (f.text or "").strip()
    raise KeyError(f"{message}.{field}")


def message_fields(message: str) -> list:
    for m in _root().iter("message"):
        if m.get("name") == message:
            return [f.get("name") for f in m.findall("field")]
    raise KeyError(message)


def all_bits(enum_name: str) -> int:
    v = 0
    for x in enum(enum_name).values():
        v |= x
    return v


def isnan(x) -> bool:
    return isinstance(x, float) and math.isnan(x)
