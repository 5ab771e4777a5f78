"""Progress lines of long in-process runs (origami_rc_ros.progress): the reporter's throttle on
a fake clock, the line, and runs split into pieces that equal the run in one bit for bit
(sheet teacher forcing and closed loop, the crawler's phases), and the CLI's lines on stderr."""

from __future__ import annotations

import io
import json
import re
from dataclasses import replace

import numpy as np
import pytest

from origami_rc_ros import progress as P
from origami_rc_ros.config import DesignConfig
from origami_rc_ros.crawler.gait import CrawlerReservoir, GaitSettings, run_gait, train_gait
from origami_rc_ros.errors import OrigamiError, ParameterError
from origami_rc_ros.reservoir import tasks as T
from origami_rc_ros.reservoir.registry import default_settings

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
    # a phase after 3.35 s of other work: the calls within the phases before (1 s apart, the
    # median) say when its next call comes, not the 3.35 s since the last call
    clock.t = 15.9
    assert rep('c', 0.5, 100.0, 500, 0.05) is None
    clock.t = 16.95
    assert rep('c', 20.5, 100.0, 20_500, 1.1) is not None


def test_the_first_call_of_a_phase_expects_the_next_as_far_as_the_calls_before():
    """A phase's first piece is short (the rate is measured on it), the next ones take about
    as long as those of the phase before: the line comes before the next call would be late."""
    clock, out = FakeClock(), io.StringIO()
    rep = P.ProgressReporter(out, every=5.0, clock=clock, terminal=False)
    for k in range(1, 4):                        # phase a: calls 1 s apart
        clock.t = float(k)
        assert rep('a', k, 10.0, 1000 * k, k) is None
    clock.t = 4.1                                # phase b after 1.05 s, its first piece 0.05 s
    assert rep('b', 0.5, 100.0, 500, 0.05) is not None
    clock.t = 5.1
    assert rep('b', 20.0, 100.0, 20_000, 1.05) is None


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


def test_a_failing_stream_ends_the_lines_not_the_run():
    class Broken(io.StringIO):
        def write(self, text):
            raise BrokenPipeError(32, 'Broken pipe')
    clock = FakeClock()
    for terminal in (False, True):
        rep = P.ProgressReporter(Broken(), every=1.0, clock=clock, terminal=terminal)
        clock.t += 2.0
        rep('a', 1.0, 2.0, 1000, 1.0)
        clock.t += 2.0
        rep('a', 2.0, 2.0, 2000, 3.0)
        rep.tick()
        rep.close()
        assert rep._mute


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
    want = 10_000 * P.CHUNK_WALL_S               # steps of CHUNK_WALL_S at 10,000 steps/s
    assert got[0] == (0, 500) and want - 1 <= got[1][1] - got[1][0] <= want
    assert got[-1][1] == 100_000


# ----------------------------------------------------------------------------- bit for bit

SMALL = DesignConfig().with_overrides(geometry={'n': 5, 'm': 5})


def _same_state(a, b) -> None:
    for k in ('x', 'v', 'acc'):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert a.step == b.step and a.t == b.t


@pytest.mark.parametrize('chunk', [1, 137, 1000])
def test_sheet_teacher_forcing_and_closed_loop_in_pieces_equal_the_run_in_one(chunk):
    """Teacher forcing with input creases (u) and a teacher, then the closed loop with an
    input and a sensor/actuator outage, split into pieces of ``chunk`` steps: the same bits
    as the runs in one (the sensor angles, the outputs and the state after)."""
    s = default_settings('modulation', quick=True)
    res = T.make_reservoir(SMALL, s, n_outputs=2)
    n, m = 1500, 1200
    rng = np.random.default_rng(3)
    z = 0.5 * np.sin(np.arange(n)[:, None] * [0.01, 0.013]) + 0.01 * rng.standard_normal((n, 2))
    u = rng.uniform(-1, 1, n + m)
    one, split = res.settled_state(), res.settled_state()
    phi1 = res.teacher_forced(one, z, n, u=u[:n])
    phi2 = T.teacher_forced(res, split, z, n, u=u[:n], chunk_steps=chunk)
    assert np.array_equal(phi1, phi2)
    _same_state(one, split)
    w = np.vstack([np.zeros((1, 2)), 0.01 * rng.standard_normal((len(res.sensor_ids), 2))])
    w[0] = -phi1[-1] @ w[1:]                    # outputs near 0: a bounded loop
    fail = np.zeros(m, dtype=bool)
    fail[400:700] = True
    z1, p1 = res.closed_loop(one, w, m, z_prev=z[-1], u=u[n:], fail=fail)
    z2, p2 = T.closed_loop(res, split, w, m, z_prev=z[-1], u=u[n:], fail=fail,
                           chunk_steps=chunk)
    assert np.array_equal(z1, z2) and np.array_equal(p1, p2) and np.abs(z1).max() > 0
    _same_state(one, split)


@pytest.mark.parametrize('chunk', [1, 999])
def test_sheet_input_only_teacher_forcing_in_pieces_equals_the_run_in_one(chunk):
    """The emulation run: input creases only, no feedback, no teacher."""
    s = default_settings('emulation', quick=True)
    res = T.make_reservoir(SMALL, s, n_outputs=3)
    u = np.random.default_rng(4).uniform(-1, 1, 2500)
    one, split = res.settled_state(), res.settled_state()
    assert np.array_equal(res.teacher_forced(one, None, len(u), u=u),
                          T.teacher_forced(res, split, None, len(u), u=u, chunk_steps=chunk))
    _same_state(one, split)


def test_a_task_with_progress_equals_the_task_without(monkeypatch):
    """pattern_generation heard by a progress callback, in pieces of MIN_CHUNK_STEPS: the same
    weights, metrics and outputs as the quiet run in one."""
    s = replace(default_settings('van_der_pol'), train=6.0, washout=1.0, fit=4.0,
                closed_loop=2.0)
    quiet = T.pattern_generation('van_der_pol', SMALL, s)
    monkeypatch.setattr(P, 'CHUNK_WALL_S', 1e-9)
    calls = []
    heard = T.pattern_generation('van_der_pol', SMALL, s, progress=lambda *a: calls.append(a))
    assert np.array_equal(quiet.readout.weights, heard.readout.weights)
    assert json.dumps(quiet.metrics) == json.dumps(heard.metrics)
    for k in quiet.arrays:
        assert np.array_equal(quiet.arrays[k], heard.arrays[k]), k
    phases = [c[0] for c in calls]
    assert phases[0] == 'teacher forcing' and phases[-1] == 'closed loop'
    assert len(calls) > 6000 // P.MIN_CHUNK_STEPS                 # many pieces
    assert calls[-1][1] == pytest.approx(2.0) and calls[-1][3] == 2000


QUICK = GaitSettings(train=3.0, washout=1.0, closed_loop=1.0, settle=0.5)


def _same_crawler(a: CrawlerReservoir, b: CrawlerReservoir) -> None:
    for k in ('x', 'v', 'acc', 'history', 'anchored', 'grip', 'anchor_ref', 'stick',
              'centroid'):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert np.array_equal(a.anchors.points, b.anchors.points)
    assert a.t == b.t and a.hold_first == b.hold_first and a.capture_ref == b.capture_ref


def _same_record(r1: dict, r2: dict) -> None:
    assert r1.keys() == r2.keys()
    for k in r1:
        assert np.array_equal(r1[k], r2[k], equal_nan=True), k


@pytest.mark.parametrize('chunk, x_every', [(137, 0), (1000, 1), (250, 3)])
def test_crawler_runs_in_pieces_equal_the_run_in_one(chunk, x_every):
    """Settling, teacher forcing with the turning input and the closed loop (the delayed
    readout's 200 samples across pieces shorter and longer than them) in pieces of ``chunk``
    steps: the same records and the same state after, bit for bit."""
    one, split = CrawlerReservoir(QUICK), CrawlerReservoir(QUICK)
    one.settle()
    split.run(500, anchors=False, chunk_steps=chunk)
    split.capture_ref = split.hold_first = True          # what settle() does after its run
    _same_crawler(one, split)
    n = 1500
    t = (np.arange(n) + 0.5) * QUICK.dt
    z = np.vstack([np.zeros((1, 2)), np.column_stack([np.sin(t), np.cos(t)])[:-1]])
    u = np.repeat(np.random.default_rng(1).uniform(-1, 1, 3), 500)
    r1 = one.run(n, z_drive=z, u=u, x_every=x_every)
    r2 = split.run(n, z_drive=z, u=u, x_every=x_every, chunk_steps=chunk)
    _same_record(r1, r2)
    _same_crawler(one, split)
    rng = np.random.default_rng(2)
    w = np.vstack([np.zeros((1, 2)), 1e-3 * rng.standard_normal((one.n_states, 2))])
    r1 = one.run(700, weights=w, z_prev=z[-1], u=0.3, x_every=x_every)
    r2 = split.run(700, weights=w, z_prev=z[-1], u=0.3, x_every=x_every, chunk_steps=chunk)
    _same_record(r1, r2)
    assert np.abs(r1['z']).max() > 0
    _same_crawler(one, split)


def test_crawler_training_and_gait_with_progress_equal_them_without(monkeypatch):
    w1, m1, c1 = train_gait(CrawlerReservoir(QUICK))
    g1 = run_gait(CrawlerReservoir(QUICK), w1, 2.0, turn=0.5, x_every=1)
    monkeypatch.setattr(P, 'CHUNK_WALL_S', 1e-9)            # pieces of MIN_CHUNK_STEPS
    calls = []
    w2, m2, c2 = train_gait(CrawlerReservoir(QUICK), progress=lambda *a: calls.append(a))
    g2 = run_gait(CrawlerReservoir(QUICK), w2, 2.0, turn=0.5, x_every=1,
                  progress=lambda *a: calls.append(a))
    assert np.array_equal(w1, w2) and json.dumps(m1) == json.dumps(m2)
    _same_record(c1, c2)
    assert json.dumps(g1['metrics']) == json.dumps(g2['metrics'])
    _same_record(g1['record'], g2['record'])
    phases = list(dict.fromkeys(c[0] for c in calls))
    assert phases == ['settling', 'teacher forcing', 'closed loop', 'gait from rest']
    assert len(calls) >= 45                   # 7000 steps: a piece of 500, then of 100


# ----------------------------------------------------------------------------- the CLI

def test_task_command_prints_progress_lines_on_stderr_only(cli, tmp_path):
    code, out, err = cli(['task', 'quadratic', '--quick', '--progress-every', '0.001',
                          '--out-dir', tmp_path, '--json', tmp_path / 'p.json'])
    assert code == 0, err
    lines = [x for x in err.splitlines()
             if not x.startswith('origami-rc task quadratic: nothing simulated yet, ')]
    assert lines and all(LINE.match(x) for x in lines), err
    phases = {LINE.match(x)['phase'] for x in lines}
    assert phases == {'quadratic: teacher forcing', 'quadratic: closed loop'}
    assert not any(LINE.match(x) for x in out.splitlines())
    # quiet, the same result
    code, out, err = cli(['task', 'quadratic', '--quick', '--no-progress',
                          '--out-dir', tmp_path, '--json', tmp_path / 'q.json'])
    assert code == 0 and err == ''
    p, q = (json.loads((tmp_path / f).read_text()) for f in ('p.json', 'q.json'))
    assert p['metrics'] == q['metrics']
    code, _, err = cli(['task', 'quadratic', '--progress-every', '0'])
    assert code == 2 and '--progress-every' in err


@pytest.mark.parametrize('chunk', [1, 4, 137])
def test_pieces_with_latency_and_hold_equal_the_run_in_one(chunk):
    """With feedback latency (3 steps) and a control period (2 steps) a piece needs the last
    lookback teachers / outputs before it, also when it is shorter than that: the pieces give
    the run in one bit for bit."""
    from dataclasses import replace
    s = replace(default_settings('van_der_pol', quick=True), latency_steps=3, control_period=2)
    res = T.make_reservoir(SMALL, s, n_outputs=2)
    assert res.lookback == 5
    n, m = 900, 700
    rng = np.random.default_rng(4)
    z = 0.5 * np.sin(np.arange(n)[:, None] * [0.01, 0.013]) + 0.01 * rng.standard_normal((n, 2))
    one, split = res.settled_state(), res.settled_state()
    phi1 = res.teacher_forced(one, z, n)
    phi2 = T.teacher_forced(res, split, z, n, chunk_steps=chunk)
    assert np.array_equal(phi1, phi2)
    w = np.vstack([np.zeros((1, 2)), 0.01 * rng.standard_normal((len(res.sensor_ids), 2))])
    w[0] = -phi1[-1] @ w[1:]
    z1, p1 = res.closed_loop(one, w, m, z_prev=z[-5:])
    z2, p2 = T.closed_loop(res, split, w, m, z_prev=z[-5:], chunk_steps=chunk)
    assert np.array_equal(z1, z2) and np.array_equal(p1, p2) and np.abs(z1).max() > 0
    _same_state(one, split)
