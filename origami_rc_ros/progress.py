"""Progress lines of long runs: the phase, the simulated time done, steps/s and the ETA.

Nothing here imports ROS or numpy (``format_eta`` is the sweep's ETA too): the in-process
tasks (``origami-rc task``, ``reproduce``), the crawler (``origami-rc crawl``) and the runs
over DDS can report through one reporter.

API
---

``ProgressReporter(stream=None, every=5.0, clock=time.monotonic, terminal=None, ...)``
    (also ``heartbeat=False``, ``beat=0.25``, ``label=''``: what runs, for the lines before
    the first call, e.g. ``'origami-rc crawl'``).  A callable
    ``reporter(phase, sim_done, sim_total, steps_done, wall_elapsed)``:

    * ``phase`` (str): what runs, e.g. ``'quadratic: teacher forcing'``;
    * ``sim_done``, ``sim_total`` [s]: simulated time done so far in the phase, and in all;
    * ``steps_done``: steps (samples) done so far in the phase;
    * ``wall_elapsed`` [s]: wall time since the phase started (steps/s and the ETA come from
      it: steps_done / wall_elapsed, and the simulated time left at the phase's rate so far).

    Call it as often as convenient (the in-process runs call it after every piece of about
    half a second of wall time).  A plain line goes to ``stream`` (default ``sys.stderr``)
    only when one is due: when the next call, expected one call interval after this one
    (after the first call of a phase: ``wall_elapsed`` after it, or the median of the last 8
    intervals within a phase if longer), would come more than ``every`` s after the last line
    (or the reporter's creation).  So while calls come regularly a line comes at least every
    ``every`` s, and no line comes that could have waited for the next call.  The throttle
    runs on ``clock`` (inject a fake one to test it).  Returns the line written or drawn,
    None when none was due; a stream that fails (a broken pipe) ends the lines, not the run.

    ``heartbeat=True`` starts a daemon thread that calls :meth:`~ProgressReporter.tick`
    every ``beat`` s: when no call came in time (work between the simulated phases: target
    signals, a static equilibrium, a readout fit, scoring, plots; the compiler), it writes
    :meth:`~ProgressReporter.status`, the last call's line followed by ``; 6 s of other work
    since`` (after its phase ended) or ``; 6 s since the last piece`` (a phase whose calls
    stopped coming).  While a phase runs and its calls come, it leaves the lines to them.
    The compiled kernels hold the GIL, so the thread speaks between the pieces of a run, not
    inside one (and not at all on waking late after one: its call comes then).  ``tick()``
    does the same by hand (the tests drive it with a fake clock).

    When ``stream`` is a terminal (``terminal=None``: ``stream.isatty()``) the reporter draws
    a tqdm bar instead of lines, with the same text beside it, redrawn in place on every
    call and tick, one bar per phase.  ``clear()`` removes the bar (call it before printing
    results on the same terminal; the next call draws a new one); ``close()`` stops the
    heartbeat and clears the bar (also ``with ProgressReporter(...) as r:``).

    The line, :func:`format_progress`::

        quadratic: teacher forcing: 42.0/100.0 s sim (42 %), 8400 steps/s, 5 s wall, ETA 7 s

``format_progress(phase, sim_done, sim_total, steps_done, wall_elapsed)``
    That line (the wall time and the ETA formatted by ``format_eta``, as
    the sweep's lines).

``prefixed(progress, prefix)``
    A callback that hands ``'prefix: phase'`` on to ``progress`` (None stays None).

``run_chunked(run, n_steps, dt, progress=None, phase='run', chunk_steps=None, multiple=1)``
    Runs ``n_steps`` as consecutive pieces ``run(start, stop)`` and calls ``progress`` after
    each; returns the list of the pieces' results.  Without ``progress`` and ``chunk_steps``
    it is one piece, ``run(0, n_steps)``.  Pieces: ``chunk_steps`` each if given; else the
    first :data:`FIRST_CHUNK_S` s of simulated time, then as many steps as :data:`CHUNK_WALL_S`
    s of wall time took in the piece before (at least :data:`MIN_CHUNK_STEPS`).  Every piece
    but the last is a multiple of ``multiple`` steps.  ``run`` must continue where the last
    piece stopped (the kernels' continuation arguments), so the pieces give the run in one
    bit for bit.
"""

from __future__ import annotations

import io
import math
import os
import statistics
import sys
import threading
import time
from collections import deque
from typing import Any, Callable, TextIO

from .errors import ParameterError

__all__ = ['ProgressReporter', 'ProgressCallback', 'format_eta', 'format_progress', 'prefixed',
           'run_chunked', 'FIRST_CHUNK_S', 'CHUNK_WALL_S', 'MIN_CHUNK_STEPS']

# (phase, sim_done [s], sim_total [s], steps_done, wall_elapsed [s])
ProgressCallback = Callable[[str, float, float, int, float], Any]

FIRST_CHUNK_S = 0.5        # s of simulated time in the first piece of a chunked run
CHUNK_WALL_S = 0.5         # s of wall time aimed at per later piece
MIN_CHUNK_STEPS = 100      # steps per piece at least (the overhead of a piece stays small)


def format_progress(phase: str, sim_done: float, sim_total: float, steps_done: int,
                    wall_elapsed: float) -> str:
    """``phase: 42.0/100.0 s sim (42 %), 8400 steps/s, 5 s wall, ETA 7 s``."""
    rate = steps_done / wall_elapsed if wall_elapsed > 0 else 0.0
    sim_rate = sim_done / wall_elapsed if wall_elapsed > 0 else 0.0
    left = max(sim_total - sim_done, 0.0)
    eta = left / sim_rate if sim_rate > 0 else (0.0 if left == 0 else math.inf)
    pct = 100.0 * sim_done / sim_total if sim_total > 0 else 100.0
    return (f'{phase}: {sim_done:.1f}/{sim_total:.1f} s sim ({pct:.0f} %), '
            f'{rate:.0f} steps/s, {format_eta(wall_elapsed)} wall, ETA {format_eta(eta)}')


class ProgressReporter:
    """Progress lines at least every ``every`` s of wall time (module docstring)."""

    def __init__(self, stream: TextIO | None = None, every: float = 5.0,
                 clock: Callable[[], float] = time.monotonic,
                 terminal: bool | None = None, heartbeat: bool = False,
                 beat: float = 0.25, label: str = '') -> None:
        for name, v in (('every', every), ('beat', beat)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(name, v, '> 0 s')
        self.stream = sys.stderr if stream is None else stream
        self.every = float(every)
        self.beat = float(beat)
        self.clock = clock
        if terminal is None:
            isatty = getattr(self.stream, 'isatty', None)
            terminal = bool(isatty and isatty())
        self.terminal = terminal
        self.label = label
        self._mute = False              # the stream failed: nothing more is written
        self._lock = threading.RLock()
        self._t0 = self._last_line = self._last_call = clock()
        self._gaps: deque[float] = deque(maxlen=8)     # the last gaps between calls of a phase
        # the last call: (phase, sim_done, sim_total, steps_done, wall_elapsed, its clock)
        self._state: tuple[str, float, float, int, float, float] | None = None
        self._bar: Any = None
        self._bar_phase: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if heartbeat:
            self._thread = threading.Thread(target=self._beat, name='progress-heartbeat',
                                            daemon=True)
            self._thread.start()

    def __call__(self, phase: str, sim_done: float, sim_total: float, steps_done: int,
                 wall_elapsed: float) -> str | None:
        with self._lock:
            now = self.clock()
            # the next call is expected as far ahead as the last one came; after the first of
            # a phase (whatever ran before it) as far as its first piece took, or as the
            # calls within the phases before came (their median) if longer: a short first
            # piece to measure the rate, then pieces of about CHUNK_WALL_S
            same = self._state is not None and self._state[0] == phase
            if same:
                gap = now - self._last_call
                self._gaps.append(gap)
            else:
                gap = max(wall_elapsed, statistics.median(self._gaps) if self._gaps else 0.0)
            self._last_call = now
            self._state = (phase, sim_done, sim_total, steps_done, wall_elapsed, now)
            line = format_progress(phase, sim_done, sim_total, steps_done, wall_elapsed)
            if self.terminal:
                self._draw(phase, line, sim_done, sim_total, new=True)
                return line
            if now - self._last_line + gap <= self.every:
                return None
            self._last_line = now
            self._write(line)
            return line

    def _write(self, line: str) -> None:
        """A line on the stream; a stream that fails (closed, a broken pipe) ends the
        reporting, not the run."""
        if self._mute:
            return
        try:
            print(line, file=self.stream, flush=True)
        except (OSError, ValueError):
            self._mute = True

    def status(self) -> str:
        """Where the run is now: the last call's line followed, after its phase ended, by
        how long other (unsimulated) work has run since (a readout fit, scoring, plots,
        setting up the next phase), or, while its phase runs, by the time since that call
        once it is a second or more; before any call, the wall time so far."""
        with self._lock:
            now = self.clock()
            if self._state is None:
                return (f'{self.label}: ' if self.label else '') + \
                    f'nothing simulated yet, {format_eta(now - self._t0)} wall'
            phase, done, total, steps, wall, at = self._state
            line = format_progress(phase, done, total, steps, wall)
            if done >= total:
                return line + f'; {format_eta(now - at)} of other work since'
            return line + (f'; {format_eta(now - at)} since the last piece' if now - at >= 1
                           else '')

    def tick(self) -> str | None:
        """The heartbeat's check (also callable by hand): the :meth:`status` line if a line
        is due (the next check, ``beat`` s ahead, would be more than ``every`` s after the
        last line) and none came; on a terminal, the bar redrawn with it.  Not while a phase
        runs and its calls come (the last less than ``every`` s ago): they report it.
        Returns the line written or drawn, None when none was due."""
        with self._lock:
            now = self.clock()
            st = self._state
            if st is not None and st[1] < st[2] and now - st[5] < self.every:
                return None
            if self.terminal:
                if self._bar is None:           # cleared: drawn again by the next call
                    return None
                line = self.status()
                self._draw(self._bar_phase or '', line, self._bar.n, self._bar.total,
                           new=False)
                return line
            if now - self._last_line + self.beat <= self.every:
                return None
            line = self.status()
            self._last_line = now
            self._write(line)
            return line

    def _beat(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(self.beat) and not self._mute:
            now = time.monotonic()
            # woken late: the GIL was held, by a compiled piece of a run as a rule, whose
            # call comes now with the news; this tick would only say it stale
            starved = now - last > self.beat + 0.5
            last = now
            if not starved:
                self.tick()

    def _draw(self, phase: str, line: str, sim_done: float, sim_total: float,
              new: bool) -> None:
        if self._mute:
            return
        try:
            self._draw_bar(phase, line, sim_done, sim_total, new)
        except (OSError, ValueError):      # the terminal went away: no more bars
            self._mute = True

    def _draw_bar(self, phase: str, line: str, sim_done: float, sim_total: float,
                  new: bool) -> None:
        from tqdm import tqdm
        if new and (self._bar is None or self._bar_phase != phase):
            self.clear()
            # a terminal that does not know its size (0 x 0, e.g. a bare pty) would get no
            # bar at all from tqdm: 100 columns and 24 rows then
            sized = _columns(self.stream) != 0
            self._bar = tqdm(total=max(sim_total, 1e-12), file=self.stream, leave=False,
                             bar_format='{bar:16} {desc}', dynamic_ncols=sized,
                             ncols=None if sized else 100, nrows=None if sized else 24,
                             mininterval=0)
            self._bar_phase = phase
        self._bar.n = min(max(sim_done, 0.0), self._bar.total)
        self._bar.set_description_str(line, refresh=False)
        self._bar.refresh()

    def clear(self) -> None:
        """Clears the terminal bar (before printing results on the terminal; the next call
        draws a new one); plain lines: nothing to do."""
        with self._lock:
            bar, self._bar, self._bar_phase = self._bar, None, None
            if bar is not None:
                try:
                    bar.close()
                except (OSError, ValueError):
                    self._mute = True

    def close(self) -> None:
        """Stops the heartbeat and clears the terminal bar: the reporter's end."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
        self._thread = None
        self.clear()

    def __enter__(self) -> ProgressReporter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _columns(stream: Any) -> int | None:
    """The terminal width of ``stream`` (None: not a terminal or not known)."""
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
        return None


def format_eta(seconds: float) -> str:
    """A duration as a progress line says it: '18 s', '2 min 5 s', '1 h 2 min', '?'."""
    if not math.isfinite(seconds):
        return '?'
    s = int(round(seconds))
    return f'{s // 3600} h {s % 3600 // 60} min' if s >= 3600 else \
        f'{s // 60} min {s % 60} s' if s >= 60 else f'{s} s'


def prefixed(progress: ProgressCallback | None, prefix: str) -> ProgressCallback | None:
    """``progress`` with ``'prefix: '`` before every phase (None: None)."""
    if progress is None:
        return None

    def report(phase: str, sim_done: float, sim_total: float, steps_done: int,
               wall_elapsed: float) -> Any:
        return progress(f'{prefix}: {phase}', sim_done, sim_total, steps_done, wall_elapsed)
    return report


def run_chunked(run: Callable[[int, int], Any], n_steps: int, dt: float,
                progress: ProgressCallback | None = None, phase: str = 'run',
                chunk_steps: int | None = None, multiple: int = 1,
                clock: Callable[[], float] = time.perf_counter) -> list[Any]:
    """``run(start, stop)`` over consecutive pieces of [0, n_steps), ``progress`` after each
    (module docstring); returns the pieces' results in order."""
    if chunk_steps is not None and not (isinstance(chunk_steps, int) and chunk_steps >= 1):
        raise ParameterError('chunk_steps', chunk_steps, 'an integer >= 1')
    if not (isinstance(multiple, int) and multiple >= 1):
        raise ParameterError('multiple', multiple, 'an integer >= 1')
    if (progress is None and chunk_steps is None) or n_steps <= 0:
        return [run(0, n_steps)]
    t0 = last = clock()
    out = []
    start = 0
    size = chunk_steps or max(1, int(round(FIRST_CHUNK_S / dt)))
    while start < n_steps:
        size = max(multiple, size - size % multiple)
        stop = min(n_steps, start + size)
        out.append(run(start, stop))
        now = clock()
        if progress is not None:
            progress(phase, stop * dt, n_steps * dt, stop, now - t0)
        if chunk_steps is None:
            # as many steps as CHUNK_WALL_S took in the last piece (its rate, not the
            # average: on a machine that slows down the pieces stay about that long)
            piece = now - last
            size = max(MIN_CHUNK_STEPS, int((stop - start) / piece * CHUNK_WALL_S)
                       if piece > 0 else 2 * size)
        start, last = stop, now
    return out
