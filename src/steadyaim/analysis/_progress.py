"""The one progress protocol of the analyses: ``progress(done, total)``.

A long analysis (a sweep, a fleet, a reproduction, a budget, a closed-loop run)
takes ``progress=None`` or a callable ``progress(done: int, total: int)``, called in
the caller's thread with the number of units finished so far (runs, logs,
flights, samples) out of ``total``. The analyses never draw anything: the
command line turns the callback into a tqdm bar on stderr
(:func:`steadyaim.cli._common.counting_bar`). The flight-log readers of
:mod:`steadyaim.io.logs` use the same protocol, in percent of the file read
(``total`` = 100).
"""

from __future__ import annotations

from collections.abc import Callable

from steadyaim._validate import check_progress  # its home: the readers (io) need it too

__all__ = ["Progress", "check_progress"]

#: ``progress(done, total)``: units finished so far out of ``total``.
Progress = Callable[[int, int], None]
