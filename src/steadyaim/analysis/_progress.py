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

__all__ = ["Progress", "check_progress"]

#: ``progress(done, total)``: units finished so far out of ``total``.
Progress = Callable[[int, int], None]


def check_progress(progress) -> Progress | None:
    """``progress`` if it is a callable, None for None (or False, "no progress").

    ``True`` (the former "draw a tqdm bar") is a TypeError saying what to pass
    instead: the analyses do not draw.
    """
    if progress is None or progress is False:
        return None
    if progress is True or not callable(progress):
        raise TypeError("progress must be None or a callable progress(done, total); the "
                        "analyses do not draw bars (the command line does, "
                        f"steadyaim.cli._common.counting_bar); got {progress!r}")
    return progress
