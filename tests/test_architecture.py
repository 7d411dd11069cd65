"""The layering rule of docs/architecture.md, read from the source: a module imports
only from its own package or from packages of a lower rank (never sideways or up)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "src" / "steadyaim"

# top-level unit of steadyaim -> rank (docs/architecture.md, "Layers")
RANK = {
    "_validate": -1, "_jitcache": -1, "conventions": -1,  # foundation
    "geometry": 0,
    "estimation": 1,
    "io": 2, "control": 2,          # readers build the maths layers' records; control is apart
    "sim": 3,
    "analysis": 4, "live": 4,
    "report": 5,
    "cli": 6,
    "__init__": 7, "__main__": 7,   # the package's public face may import anything
    "ahrs": 7,                      # public re-export module
}
# units of equal rank that are independent of each other
SIBLINGS_ALLOWED: set[tuple[str, str]] = set()  # io and control never import each other


def _unit(module: str) -> str:
    parts = module.split(".")
    if parts[-1] == "__main__":  # `python -m steadyaim.X` entry points sit on top
        return "__main__"
    return parts[1] if len(parts) > 1 else "__init__"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1] if len(parts) > 1 else parts
    return ".".join(parts)


def _imports(path: Path):
    """(line, imported steadyaim module) for every import in the file, lazy ones included."""
    tree = ast.parse(path.read_text(), filename=str(path))
    mod = _module_name(path)
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("steadyaim"):
                    yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("steadyaim"):
                continue
            if target == "steadyaim":  # from steadyaim import x: x is a unit
                for a in node.names:
                    yield node.lineno, f"steadyaim.{a.name}"
            else:
                yield node.lineno, target


def _sources():
    return sorted(PKG.rglob("*.py"))


def test_every_unit_has_a_rank():
    units = {p.relative_to(PKG).parts[0].removesuffix(".py") for p in _sources()}
    missing = sorted(units - set(RANK))
    assert not missing, f"give these a rank in docs/architecture.md and RANK: {missing}"


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(PKG)))
def test_lower_layers_never_import_higher_ones(path):
    me = _unit(_module_name(path))
    bad = []
    for line, target in _imports(path):
        other = _unit(target)
        if other == me or other not in RANK:
            continue
        if RANK[other] > RANK[me] or (
            RANK[other] == RANK[me] and (me, other) not in SIBLINGS_ALLOWED
        ):
            bad.append(f"line {line}: {me} (rank {RANK[me]}) imports {target} (rank {RANK[other]})")
    assert not bad, "\n".join(bad)


def test_the_checker_sees_a_violation():
    """The rule can fail: upward imports (absolute and relative) in a geometry module are seen."""
    probe = PKG / "geometry" / "_probe_violation_tmp.py"
    probe.write_text("from steadyaim.cli import main\nfrom ..analysis import replay\n"
                     "from steadyaim import report\n")
    try:
        found = [t for _, t in _imports(probe)]
    finally:
        probe.unlink()
    assert found == ["steadyaim.cli", "steadyaim.analysis", "steadyaim.report"]
    assert all(RANK[_unit(t)] > RANK["geometry"] for t in found)
