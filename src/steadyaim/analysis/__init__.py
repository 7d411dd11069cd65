"""Analyses (rank 4): whole studies that return data (no printing, no files).

An analysis reads through :mod:`steadyaim.io` and draws nothing: the files a study
keeps (a sweep's ``results.parquet``, a fleet's ``fleet.parquet``) are written by
:mod:`steadyaim.io.results`, and a long study reports how far it is through one
callback, ``progress(done, total)`` (:data:`Progress`, :mod:`._progress`), which
the command line draws as a bar.

* :mod:`~steadyaim.analysis.replay` — a flight log through the aiming chain;
* :mod:`~steadyaim.analysis.reproduce` — the paper's Table 2 and Figs. 2-17;
* :mod:`~steadyaim.analysis.closed_loop` — closed-loop stabilisation on a simulated
  flight and the pipeline comparison of ``steadyaim stabilize``.

Turning their results into text, CSV and figures is :mod:`steadyaim.report`'s job.
"""

from steadyaim.analysis._progress import Progress

__all__ = ["Progress"]
