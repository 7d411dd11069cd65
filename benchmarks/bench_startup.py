"""CLI start-up: whole ``steadyaim`` processes timed from outside (issue 27).

Each command is a fresh process (what a user typing it pays: interpreter, imports,
numba cache loading, the work), median of N, interleaved (a change of the machine's
load hits every row). Yardsticks in the same run: ``python -c pass`` (the interpreter
with its site packages) and ``python -c "import numpy"``; every row gives its ratio to
the latter. The console script is run as installed (``[project.scripts]``,
``steadyaim.cli:main``) by this interpreter, not through a shell shim (pyenv's adds
~0.1 s of bash that is not ours), with this tree's ``src`` first on ``PYTHONPATH``.

Targets (issue 27): ``--version`` <= 0.15 s, one ``aim`` <= 0.6 s, ``info`` on the
shared 1.4 MB DataFlash log (``pilot_0004.bin``) <= 0.8 s.
"""

from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from _timing import row

ROOT = Path(__file__).resolve().parents[1]
#: The shared 1.4 MB DataFlash log of the issue's table.
INFO_LOG = "pilot_0004.bin"
TARGETS = {"steadyaim --version": 0.15, "steadyaim aim": 0.6, "steadyaim info": 0.8}


def _shared_log() -> Path | None:
    for d in (ROOT.parent / "shared" / "data" / "ardupilot",
              ROOT.parent.parent / "shared" / "data" / "ardupilot"):
        if (d / INFO_LOG).is_file():
            return d / INFO_LOG
    return None


def _steadyaim() -> list[str]:
    """The installed console script run by this interpreter, else ``python -m steadyaim``."""
    script = Path(sys.executable).parent / "steadyaim"
    if not script.is_file():
        found = shutil.which("steadyaim")
        script = Path(found) if found else None
    if script is not None and script.read_bytes()[:2] == b"#!" and b"steadyaim.cli" in \
            script.read_bytes():
        return [sys.executable, str(script)]
    return [sys.executable, "-m", "steadyaim"]


def _env() -> dict:
    env = dict(os.environ)
    src = str(ROOT / "src")
    env["PYTHONPATH"] = os.pathsep.join([src, *filter(None, [env.get("PYTHONPATH")])])
    env.pop("STEADYAIM_DEBUG", None)
    return env


def _once(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {r.returncode}: {r.stderr.decode()[-500:]}")
    return dt


def run(quick: bool = False) -> list[dict]:
    rep = 3 if quick else 7
    env = _env()
    sa = _steadyaim()
    print(f"  steadyaim = {' '.join(sa)}; median of {rep} fresh processes, interleaved")
    cases: list[tuple[str, list[str]]] = [
        ("python -c pass", [sys.executable, "-c", "pass"]),
        ("python -c 'import numpy'", [sys.executable, "-c", "import numpy"]),
        ("steadyaim --version", [*sa, "--version"]),
        ("steadyaim --help", [*sa, "--help"]),
        ("steadyaim aim", [*sa, "aim", "--attitude", "120,60,80", "--target", "30,10"]),
    ]
    log = _shared_log()
    if log is None:
        print(f"  steadyaim info: skipped (the shared {INFO_LOG} is not under ../shared/data)")
    else:
        cases.append(("steadyaim info", [*sa, "info", str(log)]))
    for _, cmd in cases:  # warm: disk cache, numba's on-disk cache written once
        _once(cmd, env)
    times: dict[str, list[float]] = {name: [] for name, _ in cases}
    for _ in range(rep):
        for name, cmd in cases:
            times[name].append(_once(cmd, env))
    med = {name: statistics.median(t) for name, t in times.items()}
    t_np = med["python -c 'import numpy'"]
    out = []
    for name, cmd in cases:
        extra = {"ratio_vs_import_numpy": med[name] / t_np}
        if name in TARGETS:
            extra["target_s"] = TARGETS[name]
        label = " ".join(["steadyaim", *cmd[len(sa):]]) if name.startswith("steadyaim") else name
        r = row(label[:52], med[name], per="process", **extra)
        r["command"] = label
        if name in TARGETS:
            r["meets_target"] = med[name] <= TARGETS[name]
        out.append(r)
    verdict = ", ".join(f"{n.split()[1]} {med[n]:.2f} s ({'ok' if med[n] <= t else 'over'} "
                        f"{t} s)" for n, t in TARGETS.items() if n in med)
    print(f"  targets: {verdict}")
    return out


if __name__ == "__main__":
    run()
