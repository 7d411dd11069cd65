"""The layering rules of docs/architecture.md, read from the source (the AST, not a grep):

1. a module imports only from its own package or from packages of a lower rank (never
   sideways or up);
2. files are read and written only in ``io/`` and ``report/``, and printing and progress
   bars are only in ``cli/``: no module of a rank below ``report`` (``io`` excepted) opens,
   writes or reads a file, prints, draws tqdm, or touches ``sys.stdout``/``sys.stderr``.

Each rule keeps a probe that shows it can fail, run on a temporary copy of the package
(``tmp_path``), never in ``src/``.
"""

from __future__ import annotations

import ast
import shutil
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

# ---------------------------------------------------------------- rule 2: where I/O lives

#: units below report that may read and write files: the readers and writers of data
IO_UNITS = {"io"}
#: modules below report allowed I/O anyway, each with its reason
IO_EXEMPT = {
    # the numba cache guard: its one job is the stamp file beside the compiled kernels
    "steadyaim._jitcache": "numba cache stamp",
}
#: method names that only files have (Path.open/read_text/write_text..., pyarrow, pandas,
#: matplotlib); ``open`` and ``print`` as plain names are the builtins
_FILE_METHODS = {"open", "read_text", "read_bytes", "write_text", "write_bytes", "mkdir",
                 "unlink", "rmdir", "touch", "savefig", "to_parquet", "to_csv", "read_parquet",
                 "read_table", "write_table", "loadmat", "savemat", "tofile"}
_NUMPY_FILE = {"load", "save", "savez", "savez_compressed", "savetxt", "loadtxt", "genfromtxt",
               "fromfile"}
_OS_FILE = {"open", "remove", "unlink", "rename", "replace", "makedirs", "mkdir", "rmdir",
            "fdopen"}
#: modules whose import alone means drawing or file formats (tqdm bars, HDF5, .mat, figures)
_IO_MODULES = ("tqdm", "h5py", "scipy.io", "matplotlib", "shutil", "tempfile")


def _unit(module: str) -> str:
    parts = module.split(".")
    if parts[-1] == "__main__":  # `python -m steadyaim.X` entry points sit on top
        return "__main__"
    return parts[1] if len(parts) > 1 else "__init__"


def _module_name(path: Path, pkg: Path = PKG) -> str:
    rel = path.relative_to(pkg.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1] if len(parts) > 1 else parts
    return ".".join(parts)


def _imports(path: Path, pkg: Path = PKG):
    """(line, imported steadyaim module) for every import in the file, lazy ones included."""
    tree = ast.parse(path.read_text(), filename=str(path))
    mod = _module_name(path, pkg)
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


def _sources(pkg: Path = PKG):
    return sorted(pkg.rglob("*.py"))


def _import_violations(path: Path, pkg: Path = PKG) -> list[str]:
    me = _unit(_module_name(path, pkg))
    bad = []
    for line, target in _imports(path, pkg):
        other = _unit(target)
        if other == me or other not in RANK:
            continue
        if RANK[other] > RANK[me] or (
            RANK[other] == RANK[me] and (me, other) not in SIBLINGS_ALLOWED
        ):
            bad.append(f"line {line}: {me} (rank {RANK[me]}) imports {target} (rank {RANK[other]})")
    return bad


def _name(node) -> str:
    """``a.b.c`` of a Name/Attribute chain ("" if it is not one)."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
        return ".".join(reversed(parts))
    return ""


def _is_package_resource(node) -> bool:
    """``resources.files("steadyaim")...read_text()``: the package's own data, not a file
    of the user's (the shipped scenarios and presets)."""
    while isinstance(node, (ast.Attribute, ast.Call)):
        if isinstance(node, ast.Call):
            f = _name(node.func)
            if f.split(".")[-1] == "files" and "resources" in f:
                return True
            node = node.func
        else:
            node = node.value
    return False


def _io_uses(path: Path) -> list[str]:
    """Every file read or write, print, tqdm and sys.stdout/stderr use in the file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""])
            if isinstance(node, ast.ImportFrom) and node.module == "sys":
                names += [f"sys.{a.name}" for a in node.names]
            for n in names:
                if any(n == m or n.startswith(m + ".") for m in _IO_MODULES) or n in (
                        "sys.stdout", "sys.stderr"):
                    found.append(f"line {node.lineno}: imports {n}")
        elif isinstance(node, ast.Attribute) and _name(node) in (
                "sys.stdout", "sys.stderr", "sys.__stdout__", "sys.__stderr__"):
            found.append(f"line {node.lineno}: {_name(node)}")
        elif isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name) and f.id in ("open", "print", "input"):
                found.append(f"line {node.lineno}: {f.id}()")
            elif isinstance(f, ast.Attribute):
                base = _name(f.value)
                if base in ("np", "numpy") and f.attr in _NUMPY_FILE:
                    found.append(f"line {node.lineno}: {base}.{f.attr}()")
                elif base == "os" and f.attr in _OS_FILE:
                    found.append(f"line {node.lineno}: os.{f.attr}()")
                elif base == "json" and f.attr in ("dump", "load"):
                    found.append(f"line {node.lineno}: json.{f.attr}() (a file object)")
                elif f.attr in _FILE_METHODS and base != "os":
                    if f.attr in ("read_text", "read_bytes", "open") and _is_package_resource(
                            f.value):
                        continue
                    found.append(f"line {node.lineno}: .{f.attr}()")
    return found


def _io_violations(path: Path, pkg: Path = PKG) -> list[str]:
    mod = _module_name(path, pkg)
    unit = _unit(mod)
    if unit not in RANK or RANK[unit] >= RANK["report"] or unit in IO_UNITS:
        return []
    if mod in IO_EXEMPT:
        return []
    return [f"{mod} {u}" for u in _io_uses(path)]


def _package_copy(tmp_path: Path) -> Path:
    """A copy of the package's sources under ``tmp_path`` (the probes write there)."""
    dst = tmp_path / "src" / "steadyaim"
    shutil.copytree(PKG, dst, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc",
                                                            "*.pyc", ".numba*"))
    return dst


# ---------------------------------------------------------------- the tests


def test_every_unit_has_a_rank():
    units = {p.relative_to(PKG).parts[0].removesuffix(".py") for p in _sources()}
    missing = sorted(units - set(RANK))
    assert not missing, f"give these a rank in docs/architecture.md and RANK: {missing}"


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(PKG)))
def test_lower_layers_never_import_higher_ones(path):
    bad = _import_violations(path)
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(PKG)))
def test_files_and_terminal_only_in_io_report_and_cli(path):
    bad = _io_violations(path)
    assert not bad, ("file I/O, printing or progress bars below report/ (move the reading "
                     "or writing to io/ or report/, the printing to cli/):\n" + "\n".join(bad))


def test_the_exemptions_are_still_needed():
    """An exempt module that no longer does any I/O loses its exemption."""
    for mod, why in IO_EXEMPT.items():
        path = PKG.parent.joinpath(*mod.split(".")).with_suffix(".py")
        assert path.is_file(), f"{mod} ({why}) is gone: drop it from IO_EXEMPT"
        assert _io_uses(path), f"{mod} ({why}) does no I/O any more: drop it from IO_EXEMPT"


def test_the_import_rule_sees_a_violation(tmp_path):
    """The rule can fail: upward imports (absolute and relative) in a geometry module of a
    temporary copy of the package are seen, and only they."""
    pkg = _package_copy(tmp_path)
    probe = pkg / "geometry" / "_probe_violation.py"
    probe.write_text("from steadyaim.cli import main\nfrom ..analysis import replay\n"
                     "from steadyaim import report\nfrom steadyaim.geometry import aiming\n")
    found = [t for _, t in _imports(probe, pkg)]
    assert found == ["steadyaim.cli", "steadyaim.analysis", "steadyaim.report",
                     "steadyaim.geometry"]
    bad = {p.name: _import_violations(p, pkg) for p in _sources(pkg)}
    assert {k for k, v in bad.items() if v} == {"_probe_violation.py"}
    assert [b.split(":")[0] for b in bad["_probe_violation.py"]] == ["line 1", "line 2",
                                                                     "line 3"]


def test_the_io_rule_sees_a_violation(tmp_path):
    """The rule can fail: every kind of file, terminal or progress use in an analysis module
    of a temporary copy of the package is seen, and a package-resource read is not."""
    pkg = _package_copy(tmp_path)
    probe = pkg / "analysis" / "_probe_io.py"
    lines = [
        "import sys",                                                    # 1 (fine)
        "from importlib import resources",                               # 2 (fine)
        "from pathlib import Path",                                      # 3 (fine)
        "import numpy as np",                                            # 4 (fine)
        "from tqdm import tqdm",                                         # 5
        "def f(p, rows):",                                               # 6
        "    print(rows)",                                               # 7
        "    Path(p).write_text('x')",                                   # 8
        "    with open(p) as fh:",                                       # 9
        "        fh.read()",                                             # 10 (the open is seen)
        "    sys.stderr.write('x')",                                     # 11
        "    Path(p).read_bytes()",                                      # 12
        "    np.save(p, rows)",                                          # 13
        "    rows.to_parquet(p)",                                        # 14
        "    Path(p).mkdir()",                                           # 15
        "    import h5py",                                               # 16
        "    return resources.files('steadyaim').joinpath('x').read_text()",  # 17 (fine)
    ]
    probe.write_text("\n".join(lines) + "\n")
    bad = {_module_name(p, pkg): _io_violations(p, pkg) for p in _sources(pkg)}
    assert {k for k, v in bad.items() if v} == {"steadyaim.analysis._probe_io"}
    seen = [int(b.split("line ")[1].split(":")[0]) for b in bad["steadyaim.analysis._probe_io"]]
    assert sorted(seen) == [5, 7, 8, 9, 11, 12, 13, 14, 15, 16]
    # the same file in io/ is allowed, and in cli/ too (above report)
    for where in ("io", "cli"):
        moved = pkg / where / "_probe_io.py"
        shutil.copy(probe, moved)
        assert not _io_violations(moved, pkg), where
