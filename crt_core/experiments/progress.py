"""Progress lines with an estimate of the time left, for the long commands (``crt grid``, ``crt human mos`` /
``errors``, ``crt reproduce`` and ``make paper``).

Two forms, both written to stderr and both saying what is running, k of n, the time elapsed and the time left:

- :func:`progress_bar`: a ``tqdm.auto`` bar for loops of many similar items (the pictures of a rating page), in
  the words of :data:`BAR_FORMAT` ("pictures: 12 of 50 [00:41 elapsed, about 02:13 left]");
- :class:`LoopProgress`: one line per finished item for loops of few, unequal items (the notebooks of the main
  job, the runs of a grid), where a bar would sit still for minutes. Its estimate weighs what is left by each
  item's expected cost (a previous job's time, an epoch cap × step cost), so a short first item does not
  promise an early end; without costs every item counts alike.

Library functions that notebooks call take ``progress: bool`` and leave it off by default (or the notebooks pass
``progress=False``), so that no bar or line lands in the outputs of the executed notebooks; the commands turn it
on. The estimate is a plain extrapolation of the elapsed time, and the line says "about".
"""
from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import IO, Any

from tqdm.auto import tqdm

BAR_FORMAT = "{desc}: {n_fmt} of {total_fmt} [{elapsed} elapsed, about {remaining} left]"
MIN_INTERVAL = 0.5     # seconds between two redraws of a bar (tqdm's mininterval); 0 draws every update


def progress_bar(total: int, desc: str, enabled: bool = True, unit: str = "item") -> Any:
    """A tqdm bar on stderr that reads "desc: k of n [elapsed, about ... left]"; disabled (prints nothing) unless
    ``enabled``. Use it as a context manager and call ``update(1)`` per finished item."""
    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, file=sys.stderr, bar_format=BAR_FORMAT,
                mininterval=MIN_INTERVAL, dynamic_ncols=False)


def format_duration(seconds: float | None) -> str:
    """``seconds`` as "42 s", "3 min 05 s" or "1 h 02 min"; "?" when unknown."""
    if seconds is None or not math.isfinite(seconds):
        return "?"
    s = max(0, int(round(seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


def time_left(elapsed: float, done_cost: float, todo_cost: float) -> float | None:
    """Seconds left: ``elapsed`` × (expected cost of what remains / expected cost of what is done). None before
    anything with a cost has finished (nothing to extrapolate from)."""
    if todo_cost <= 0:
        return 0.0
    if done_cost <= 0:
        return None
    return elapsed * todo_cost / done_cost


def progress_line(label: str, done: int, total: int, elapsed: float, left: float | None,
                  finished: str | None = None, running: Sequence[str] = ()) -> str:
    """One line: "label: k of n done (last: X; running: Y), 3 min 05 s elapsed, about 12 min 40 s left"."""
    notes = ([f"last: {finished}"] if finished else []) + ([f"running: {', '.join(running)}"] if running else [])
    where = f" ({'; '.join(notes)})" if notes else ""
    return (f"{label}: {done} of {total} done{where}, {format_duration(elapsed)} elapsed, "
            f"about {format_duration(left)} left")


class LoopProgress:
    """The progress of a loop over named items of unequal length, one line per finished item.

    ``items``: every item's name in the loop (those to do, in any order); ``costs``: name → expected cost in any
    unit (seconds of an earlier run, epochs × step cost); a missing or non-positive cost counts as the mean of the
    known ones (1 when none is known). ``seconds``: the costs are seconds (an earlier run's times), so before
    anything has finished the estimate is their sum. ``label`` opens each line ("crt reproduce"). Lines go to
    ``stream`` (default stderr) when ``enabled``; :meth:`begin` and :meth:`finished` return the line either way.
    """

    def __init__(self, label: str, items: Sequence[str], costs: Mapping[str, float] | None = None,
                 enabled: bool = True, stream: IO[str] | None = None, seconds: bool = False,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        known = {k: float(v) for k, v in (costs or {}).items() if k in items and v and float(v) > 0}
        fill = sum(known.values()) / len(known) if known else 1.0
        self.label, self.enabled, self.stream, self.clock = label, enabled, stream, clock
        self.seconds = seconds and bool(known)
        self.cost = {name: known.get(name, fill) for name in items}
        self.todo: dict[str, float] = dict(self.cost)
        self.done_cost, self.done = 0.0, 0
        self.started = clock()

    @property
    def total(self) -> int:
        return len(self.cost)

    def elapsed(self) -> float:
        return self.clock() - self.started

    def left(self) -> float | None:
        """Estimated seconds left (None until an item has finished, unless the costs are seconds)."""
        if self.done_cost <= 0 and self.seconds:
            return sum(self.todo.values())
        return time_left(self.elapsed(), self.done_cost, sum(self.todo.values()))

    def _say(self, line: str) -> str:
        if self.enabled:
            print(line, file=self.stream or sys.stderr, flush=True)
        return line

    def begin(self, running: Sequence[str] = ()) -> str:
        """Print and return the opening line (0 of n done; ``running``: what starts now)."""
        return self._say(progress_line(self.label, self.done, self.total, self.elapsed(), self.left(),
                                       running=running))

    def finished(self, name: str, running: Sequence[str] = ()) -> str:
        """Mark ``name`` done, print and return the line (``running``: the items in flight, if any)."""
        if name not in self.cost:
            raise KeyError(f"{self.label}: {name!r} is not one of the loop's {self.total} items")
        if name in self.todo:
            self.done_cost += self.todo.pop(name)
            self.done += 1
        return self._say(progress_line(self.label, self.done, self.total, self.elapsed(), self.left(),
                                       finished=name, running=running))
