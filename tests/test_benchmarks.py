"""The benchmark scripts stay runnable: each imports against today's package.

A benchmark that imports a name the library no longer has (a private helper renamed in
a refactor) would fail only when somebody runs ``python benchmarks/run.py``; importing
every script here catches it in CI without timing anything.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
#: ``run.py``'s sections and their helpers, and live_rss.py (the two stand-alone studies,
#: kalman_before_after.py and replay_filter_placement.py, do their work on import).
SCRIPTS = sorted(p.stem for p in BENCH.glob("*.py") if p.stem.startswith("bench_")
                 or p.stem in ("run", "compare", "_timing", "live_rss"))


@pytest.fixture(autouse=True)
def _bench_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCH))


@pytest.mark.parametrize("name", SCRIPTS)
def test_benchmark_script_imports(name):
    sys.modules.pop(name, None)
    importlib.import_module(name)


def test_run_knows_every_bench_module():
    run = importlib.import_module("run")
    benches = {n.removeprefix("bench_") for n in SCRIPTS if n.startswith("bench_")}
    assert benches == set(run.SECTIONS)
