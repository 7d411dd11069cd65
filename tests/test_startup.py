"""Start-up (issue 27): what a fresh ``steadyaim`` process imports.

Each case runs the console script's own entry (``[project.scripts]``: ``from
steadyaim.cli import main``) in a new interpreter with this tree's ``src`` first on
``PYTHONPATH`` and reads ``sys.modules`` after the command ran. The times are a
benchmark (``benchmarks/bench_startup.py``), not a test.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
HEAVY = ("numpy", "numba", "scipy", "matplotlib", "dask", "distributed", "plotly", "pymavlink",
         "pyulog", "pyarrow", "pymap3d", "h5py", "tqdm")

_PROBE = """
import contextlib, io, json, sys
from steadyaim.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        code = main(sys.argv[1:])
    except SystemExit as e:
        code = e.code
print(json.dumps({"code": code, "stdout": out.getvalue(),
                  "modules": sorted({m.split(".")[0] for m in sys.modules})}))
"""


def _run(*argv: str) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), *filter(None, [env.get("PYTHONPATH")])])
    r = subprocess.run([sys.executable, "-c", _PROBE, *argv], env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.splitlines()[-1])


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["aim", "--help"]])
def test_version_and_help_import_nothing_heavy(argv):
    got = _run(*argv)
    assert got["code"] == 0
    assert got["stdout"].strip()
    assert sorted(set(got["modules"]) & set(HEAVY)) == []


def test_version_is_the_package_version():
    import steadyaim

    assert _run("--version")["stdout"].strip() == f"steadyaim {steadyaim.__version__}"


def test_one_aim_answer_loads_no_numba_and_no_scipy():
    """One ``aim`` answer: numpy for the mount matrix, the plain-Python twin of the kernel
    for the chain (tests/test_aiming.py holds them equal); no numba, no scipy."""
    got = _run("aim", "--attitude", "120,60,80", "--target", "30,10", "--json")
    assert got["code"] == 0
    assert sorted(set(got["modules"]) & set(HEAVY)) == ["numpy"]
    import steadyaim as sa

    res = json.loads(got["stdout"])
    az, el = sa.aim(120.0, 60.0, 80.0, 30.0, 10.0, degrees=True)
    assert res["azimuth_deg"] == pytest.approx(az, abs=1e-10)
    assert res["pitch_deg"] == pytest.approx(el, abs=1e-10)


def test_import_steadyaim_is_light_and_its_names_resolve_lazily():
    r = subprocess.run(
        [sys.executable, "-c",
         "import sys, steadyaim; light = 'numpy' not in sys.modules; "
         "steadyaim.Aimer; print(light, 'numpy' in sys.modules)"],
        env={**os.environ, "PYTHONPATH": str(SRC)}, capture_output=True, text=True,
        timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["True", "True"]
