"""The progress reporter (origami_rc_ros.progress): its throttle on a fake clock, the line,
the heartbeat, the terminal bar and runs in pieces."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest

from origami_rc_ros import progress as P
from origami_rc_ros.errors import OrigamiError, ParameterError

LINE = re.compile(r'^(?P<phase>.+): (?P<done>\d+\.\d)/(?P<total>\d+\.\d) s sim \(\d+ %\), '
                  r'\d+ steps/s, .+ wall, ETA .+$')


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _lines(stream: io.StringIO) -> list[str]:
    return [x for x in stream.getvalue().splitlines() if x]


# ----------------------------------------------------------------------------- the reporter

def test_the_line_has_phase_sim_time_steps_per_second_and_eta():
    line = P.format_progress('quadratic: teacher forcing', 42.0, 100.0, 42_000, 5.0)
    assert line == ('quadratic: teacher forcing: 42.0/100.0 s sim (42 %), 8400 steps/s, '
                    '5 s wall, ETA 7 s')
    assert LINE.match(line)
    assert P.format_progress('p', 0.0, 10.0, 0, 0.0).endswith('0 steps/s, 0 s wall, ETA ?')
    assert P.format_progress('p', 600.0, 1000.0, 600_000, 120.0).endswith(
        '5000 steps/s, 2 min 0 s wall, ETA 1 min 20 s')


@pytest.mark.parametrize('gap, interval', [(1.0, 5.0), (0.7, 4.9), (2.0, 4.0), (0.25, 5.0)])
def test_lines_come_at_least_every_5_s_and_no_more_often_than_needed(gap, interval):
    """Calls every ``gap`` s: a line comes at the last call before the next would be more than
    5 s after the previous line, so the lines are ``interval`` s apart (never more)."""
    clock, out = FakeClock(), io.StringIO()
    rep = P.ProgressReporter(out, every=5.0, clock=clock, terminal=False)
    printed = []
    n = int(round(60.0 / gap))
    for k in range(1, n + 1):
        clock.t = k * gap
        if rep('run', k * gap, 60.0, k * 100, k * gap) is not None:
            printed.append(clock.t)
    assert len(_lines(out)) == len(printed) > 0
    assert all(LINE.match(x) for x in _lines(out))
    starts = np.diff([0.0] + printed)
    assert np.allclose(starts, interval) and starts.max() <= 5.0 + 1e-9
    # the line after the last one printed would have been due later than 5 s after it
    assert starts.min() + gap > 5.0 - 1e-9


def test_a_long_piece_is_reported_at_once_and_a_short_run_not_at_all():
    clock, out = FakeClock(), io.StringIO()
    rep = P.ProgressReporter(out, every=5.0, clock=clock, terminal=False)
    for t in (1.0, 2.0, 3.0, 3.9):               # a run of 3.9 s: no line
        clock.t = t
        assert rep('a', t, 10.0, 1, t) is None
    clock.t = 12.0                               # a piece of 8.1 s: a line at its end
    assert rep('a', 9.0, 10.0, 9000, 12.0) is not None
    clock.t = 12.5                               # and then none again at once
    assert rep('b', 1.0, 10.0, 1000, 0.5) is None
    assert len(_lines(out)) == 1 and _lines(out)[0].startswith('a: 9.0/10.0 s sim (90 %)')
    # a phase after 4.4 s of other work: its first piece (0.05 s) says when the next call
    # comes, not the 4.4 s since the last call
    clock.t = 16.95
    assert rep('c', 0.5, 100.0, 500, 0.05) is None
    clock.t = 17.05
    assert rep('c', 1.5, 100.0, 1500, 0.15) is not None


def test_the_heartbeat_speaks_for_the_work_between_the_calls():
    """tick() (what the heartbeat thread runs every ``beat`` s): a line when the next tick
    would be late and no call came: before any call, after a phase's end (the other work
    since), and in a phase whose calls stopped coming; not while they come."""
    clock, out = FakeClock(), io.StringIO()
    rep = P.ProgressReporter(out, every=5.0, clock=clock, terminal=False, beat=0.25)
    clock.t = 4.7
    assert rep.tick() is None                     # 4.7 + 0.25 s: still in time
    clock.t = 4.8
    assert rep.tick() == 'nothing simulated yet, 5 s wall'
    rep.label = 'origami-rc task quadratic'
    assert rep.status() == 'origami-rc task quadratic: nothing simulated yet, 5 s wall'
    clock.t = 6.0
    assert rep.tick() is None
    rep('a: teacher forcing', 10.0, 100.0, 10_000, 1.0)      # the first piece took 1 s
    clock.t = 9.8
    assert rep.tick() is None                     # the phase runs: its calls report it
    clock.t = 11.5
    assert rep.tick() == ('a: teacher forcing: 10.0/100.0 s sim (10 %), 10000 steps/s, '
                          '1 s wall, ETA 9 s; 6 s since the last piece')
    rep('a: closed loop', 10.0, 10.0, 10_000, 0.5)
    assert rep.tick() is None
    clock.t = 16.3
    assert rep.tick() == ('a: closed loop: 10.0/10.0 s sim (100 %), 20000 steps/s, 0 s wall, '
                          'ETA 0 s; 5 s of other work since')
    assert len(_lines(out)) == 3


def test_the_heartbeat_thread_starts_and_stops():
    rep = P.ProgressReporter(io.StringIO(), terminal=False, heartbeat=True)
    thread = rep._thread
    assert thread is not None and thread.is_alive() and thread.daemon
    rep.close()
    assert not thread.is_alive() and rep._thread is None
    rep.close()                                   # twice: nothing more to do


def test_on_a_terminal_a_bar_is_redrawn_on_every_call_and_cleared_at_the_end():
    clock, out = FakeClock(), io.StringIO()
    with P.ProgressReporter(out, clock=clock, terminal=True) as rep:
        for k in (1, 2):
            clock.t = 0.1 * k
            line = rep('phase one', 5.0 * k, 10.0, 5000 * k, 0.1 * k)
            assert line is not None and line in out.getvalue()
        rep('phase two', 1.0, 4.0, 1000, 0.2)
        clock.t = 3.0
        assert rep.tick() is None                       # phase two runs: left to its calls
        clock.t = 9.0
        assert rep.tick().endswith('; 9 s since the last piece')    # redrawn
        rep.clear()
        assert rep.tick() is None                       # cleared: until the next call
    text = out.getvalue()
    assert '\r' in text and 'phase one: 10.0/10.0 s sim (100 %)' in text
    assert 'phase two: 1.0/4.0 s sim (25 %)' in text


def test_prefixed_and_bad_arguments():
    calls = []
    cb = P.prefixed(lambda *a: calls.append(a), '[2/11] quadratic')
    cb('closed loop', 1.0, 10.0, 1000, 0.1)
    assert calls == [('[2/11] quadratic: closed loop', 1.0, 10.0, 1000, 0.1)]
    assert P.prefixed(None, 'x') is None
    for kwargs in ({'every': 0}, {'every': float('nan')}):
        with pytest.raises(ParameterError, match='every'):
            P.ProgressReporter(io.StringIO(), **kwargs)
    with pytest.raises(OrigamiError, match='chunk_steps'):
        P.run_chunked(lambda a, b: None, 10, 1e-3, chunk_steps=0)
    assert set(P.__all__) >= {'ProgressReporter', 'format_progress', 'prefixed', 'run_chunked'}


def test_run_chunked_covers_the_run_in_pieces_and_reports_after_each():
    seen, calls = [], []
    pieces = P.run_chunked(lambda a, b: seen.append((a, b)) or (a, b), 1000, 1e-3,
                           progress=lambda *a: calls.append(a), phase='x', chunk_steps=300)
    assert pieces == seen == [(0, 300), (300, 600), (600, 900), (900, 1000)]
    assert [c[3] for c in calls] == [300, 600, 900, 1000]
    assert [c[1] for c in calls] == pytest.approx([0.3, 0.6, 0.9, 1.0])
    assert all(c[0] == 'x' and c[2] == pytest.approx(1.0) for c in calls)
    assert P.run_chunked(lambda a, b: (a, b), 1000, 1e-3) == [(0, 1000)]     # quiet: in one
    assert P.run_chunked(lambda a, b: (a, b), 0, 1e-3, progress=print) == [(0, 0)]
    # pieces a multiple of `multiple` steps (x_every), but the last
    got = P.run_chunked(lambda a, b: (a, b), 1000, 1e-3, chunk_steps=250, multiple=3)
    assert all((b - a) % 3 == 0 for a, b in got[:-1]) and got[-1][1] == 1000
    # adaptive pieces: the first FIRST_CHUNK_S s, then about CHUNK_WALL_S of wall time each
    clock = FakeClock()

    def run(a, b):
        clock.t += (b - a) * 1e-4                # 10,000 steps/s
        return (a, b)
    got = P.run_chunked(run, 100_000, 1e-3, progress=lambda *a: None, clock=clock)
    assert got[0] == (0, 500) and 9_999 <= got[1][1] - got[1][0] <= 10_000
    assert got[-1][1] == 100_000
