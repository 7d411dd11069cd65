"""The analyses' one progress protocol, ``progress(done, total)``: the analyses call it and
draw nothing; the command line draws it as a tqdm bar on a terminal's stderr only."""

from __future__ import annotations

import io
import sys

import pytest

from steadyaim.analysis._dask import TaskFailed, run_tasks
from steadyaim.analysis._progress import check_progress
from steadyaim.cli._common import counting_bar


def _square(x):
    if x == 3:
        raise RuntimeError("boom")
    return x * x


def test_check_progress_takes_a_callable_or_nothing():
    assert check_progress(None) is None and check_progress(False) is None
    f = [].append
    assert check_progress(f) is f
    with pytest.raises(TypeError, match="progress.done, total."):
        check_progress(True)  # the former "draw a tqdm bar": the analyses do not draw
    with pytest.raises(TypeError):
        check_progress(3)


def test_run_tasks_reports_every_result_once_up_to_the_total():
    seen = []
    out = run_tasks(_square, range(6), scheduler="none",
                    progress=lambda d, t: seen.append((d, t)))
    assert seen == [(k, 6) for k in range(1, 7)]  # a failed task counts as done too
    assert isinstance(out[3], TaskFailed) and out[:3] == [0, 1, 4]
    seen.clear()
    run_tasks(_square, [], scheduler="none", progress=lambda d, t: seen.append((d, t)))
    assert seen == []  # nothing to do: no call (no bar appears)


def test_counting_bar_draws_on_stderr_only_when_enabled(monkeypatch, capsys):
    with counting_bar(False, "runs", "run") as progress:  # --json or not a terminal
        assert progress is None
    fake = io.StringIO()
    monkeypatch.setattr(sys, "stderr", fake)
    with counting_bar(True, "sweep", "run") as progress:
        for k in range(1, 5):
            progress(k, 4)
    text = fake.getvalue()
    assert "sweep" in text and "4/4" in text and "run" in text
    assert capsys.readouterr().out == ""  # never on stdout (the JSON's place)


def test_closed_loop_reports_every_sample():
    import steadyaim as sa

    calm = sa.preset_scenario("weak").replace(turbulence=False, gust_amplitude=(0.0, 0.0, 0.0))
    fl = sa.simulate_flight(calm, seed=0, duration=0.5)
    seen = []
    ref = sa.simulate_closed_loop(fl)
    r = sa.simulate_closed_loop(fl, progress=lambda d, t: seen.append((d, t)))
    assert seen == [(k, len(fl)) for k in range(1, len(fl) + 1)]
    assert (r.los_error == ref.los_error).all()  # watching does not change the result


def test_sweep_reports_the_runs_it_does_and_resumes_silently(tmp_path, monkeypatch):
    import steadyaim.analysis.sweep as sw

    p = tmp_path / "s.toml"
    p.write_text('base = "weak"\nduration_s = 1.0\nseeds = 3\n[axes]\nfilter = ["none", "cv"]\n')
    spec = sw.load_sweep_spec(p)

    def fake_run(task):  # no simulation: the progress plumbing is under test
        return {"cell": task.cell_index, **task.cell, "seed": task.seed,
                **{m: float(task.seed) for m in sw.METRICS}, "runtime_s": 0.0, "error": None}

    monkeypatch.setattr(sw, "run_one", fake_run)
    seen = []
    res = sw.run_sweep(spec, tmp_path / "o", scheduler="none",
                       progress=lambda d, t: seen.append((d, t)))
    assert res["ran"] == 6 and seen == [(k, 6) for k in range(1, 7)]
    seen.clear()
    res = sw.run_sweep(spec, tmp_path / "o", scheduler="none",
                       progress=lambda d, t: seen.append((d, t)))
    assert (res["ran"], res["skipped"], seen) == (0, 6, [])  # all done: nothing to report
    # the resumed rows are the saved ones: each cell's mean over seeds 0, 1, 2 is 1
    assert [c[f"{sw.METRICS[0]}_mean"] for c in res["summary"]] == [1.0, 1.0]
