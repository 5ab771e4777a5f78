"""The paper's section 4 findings, each checked against a sweep's results (issue 16 item 3).

Reads the ``STUDY.json`` files of ``origami-rc sweep`` in one or more directories and prints,
per finding, the measured figures and whether the finding is reproduced under the stated
criterion; ``--json`` writes the same.  With several directories (e.g. today's model and an
older run kept beside it) each finding gets a column per directory.

    python bench/parametric_trends.py docs/parametric docs/parametric/clamped_2026-12-15 \\
        --names rollers clamped --json docs/parametric/trends.json
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path
from typing import Any, Callable

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TASKS = ('quadratic', 'van_der_pol')


def load(d: Path) -> dict[str, list[dict]]:
    out = {}
    for p in sorted(d.glob('*.json')):
        rec = json.loads(p.read_text())
        if isinstance(rec, dict) and 'results' in rec and 'study' in rec:
            out[rec['study']] = rec['results']
    return out


def _ok(rs):
    return [r['mse_combined'] for r in rs if not r['failed']]


def _med(v):
    return statistics.median(v) if v else math.nan


def _sel(res, study, task, group=None, pred: Callable[[dict], bool] | None = None):
    return [r for r in res.get(study, []) if r['task'] == task
            and (group is None or r['group'] == group) and (pred is None or pred(r))]


def _fmt(x) -> str:
    return '-' if x is None or (isinstance(x, float) and not math.isfinite(x)) else f'{x:.2g}'


LEGACY_SEED = 0     # the layout seed of sweeps before --base-layouts (their results name none)


def base_mse(res, task) -> float | None:
    """The base design's MSE: the feedback study's 9x9 result with the layout seed that the
    later studies vary (``layout_seed`` in their results; sweeps before it used seed 0)."""
    seeds = {r.get('layout_seed', LEGACY_SEED)
             for s in ('mass', 'stiffness', 'imperfection') for r in res.get(s, [])
             if r['task'] == task}
    if len(seeds) != 1:
        return None
    seed = seeds.pop()
    v = _ok(_sel(res, 'feedback', task, 'FB 9x9', lambda r: r['seed'] == seed))
    return v[0] if v else None


def findings(res: dict[str, list[dict]]) -> list[dict[str, Any]]:
    rows = []

    def add(name, paper, task, measured, reproduced):
        rows.append({'finding': name, 'paper': paper, 'task': task, 'measured': measured,
                     'reproduced': reproduced})
    for task in TASKS:
        fb = _sel(res, 'feedback', task, 'FB 9x9')
        if fb:
            v = _ok(fb)
            spread = max(v) / min(v) if v else math.nan
            add('feedback layout matters', 'the feedback distribution affects the MSE '
                'significantly; poor ones fail', task,
                f'{len(v)} of {len(fb)} work, MSE {_fmt(min(v))} - {_fmt(max(v))} '
                f'(x{spread:.0f}), failed {len(fb) - len(v)}',
                bool(spread >= 10 or len(v) < len(fb)))
        small = _sel(res, 'feedback', task, 'FB 7x7')
        if fb and small:
            a, b = _ok(fb), _ok(small)
            add('9x9 beats 7x7', 'the larger 9x9 sheet performs better', task,
                f'median {_fmt(_med(a))} vs {_fmt(_med(b))}, failed {len(fb) - len(a)} vs '
                f'{len(small) - len(b)}', bool(_med(a) < _med(b)))
        base = base_mse(res, task)
        for study, group, name, paper in (
                ('mass', 'M 1-50 g', 'random mass (1 - 50 g) changes the MSE markedly',
                 'highly sensitive: random nodal masses raise or lower the MSE significantly'),
                ('mass', 'M 1-13 g', 'random mass (1 - 13 g, the base mean) changes the MSE '
                 'markedly', 'highly sensitive: random nodal masses raise or lower the MSE '
                 'significantly'),
                ('stiffness', 'K', 'random crease stiffness is at par',
                 'much less sensitive; at par with the base design')):
            rs = _sel(res, study, task, group)
            if not rs or base is None:
                continue
            v = _ok(rs)
            lower = sum(x < base / 2 for x in v)
            higher = sum(x > 2 * base for x in v)
            measured = (f'base {_fmt(base)}; {len(v)} of {len(rs)} work, median '
                        f'{_fmt(_med(v))}, {lower} below base/2, {higher} above 2 x base')
            if study == 'mass':
                ok = bool(v) and lower >= 1 and higher >= 1 and len(v) >= len(rs) / 2
            else:
                ok = bool(v) and _med(v) <= 2 * base and len(v) == len(rs)
            add(name, paper, task, measured, ok)
        for chi in (0.05, 0.1):
            rs = _sel(res, 'imperfection', task, f'V chi={chi:g}a')
            if not rs or base is None:
                continue
            v = _ok(rs)
            add(f'small imperfection (chi = {chi:g}a) does no harm',
                'small imperfections do not worsen the MSE significantly, may lower it', task,
                f'base {_fmt(base)}; {len(v)} of {len(rs)} work, median {_fmt(_med(v))}, '
                f'best {_fmt(min(v) if v else None)}',
                bool(v) and len(v) == len(rs) and _med(v) <= 2 * base)
        rs = _sel(res, 'imperfection', task, 'V chi=0.4a')
        if rs:
            v = _ok(rs)
            add("Table 3's chi = 0.4a", 'used as the imperfection of Table 3 (a working '
                'sheet implied)', task, f'{len(v)} of {len(rs)} work', len(v) > len(rs) / 2)
    geo = res.get('geometry', [])
    if geo:
        per = {}
        for theta in (50.0, 60.0, 70.0):
            rs = [r for r in geo if r['theta_deg'] == theta]
            v = _ok(rs)
            best = min((r for r in rs if not r['failed']), key=lambda r: r['mse_combined'],
                       default=None)
            per[theta] = (len(rs) - len(v), _med(v), best)
        fails = [per[t][0] for t in (50.0, 60.0, 70.0)]
        meds = [per[t][1] for t in (50.0, 60.0, 70.0)]
        add('flatter sheets fail more', 'at theta = 50 deg the task fails more often than at 60'
            ' and 70', 'quadratic', f'failed {fails[0]} / {fails[1]} / {fails[2]} of 100 at '
            'theta 50 / 60 / 70', fails[0] > fails[1] and fails[0] > fails[2])
        add('more folded, lower MSE', 'the MSE falls as theta increases', 'quadratic',
            f'median {_fmt(meds[0])} / {_fmt(meds[1])} / {_fmt(meds[2])}',
            bool(meds[0] > meds[1] > meds[2]))
        bests = [per[t][2] for t in (50.0, 60.0, 70.0) if per[t][2]]
        where = '; '.join(f"theta {b['theta_deg']:g}: a/b {b['a_over_b']:.2f}, gamma "
                          f"{b['gamma_deg']:.0f}, {_fmt(b['mse_combined'])}" for b in bests)
        near = [b for b in bests if (abs(b['a_over_b'] - 1.5) <= 0.5
                                     and abs(b['gamma_deg'] - 45) <= 10)
                or (abs(b['a_over_b'] - 2.5) <= 0.5 and abs(b['gamma_deg'] - 60) <= 10)]
        add('best near a/b 1.5, gamma 45 and a/b 2.5, gamma 60', 'two optima, MSE ~1e-7',
            'quadratic', where, len(near) >= 2)
    for task in TASKS:
        act = {}
        for frac in (0.2, 0.3, 0.4, 0.5):
            for label in ('N_s = N', 'N_s = N_a'):
                rs = _sel(res, 'actuators', task, f'{label}, {frac:g}N')
                if rs:
                    act[(label, frac)] = (len(rs) - len(_ok(rs)), _med(_ok(rs)), len(rs))
        if not act:
            continue
        f02 = act.get(('N_s = N_a', 0.2))
        if f02:
            add('20 % feedback may fail', 'with 0.2N feedback (and sensor) creases the quadratic '
                'task might fail', task, f'N_s = N_a: {f02[0]} of {f02[2]} fail; N_s = N: '
                f"{act[('N_s = N', 0.2)][0]} of {act[('N_s = N', 0.2)][2]}", f02[0] > 0)
        m = [act[('N_s = N', f)][1] for f in (0.3, 0.4, 0.5)]
        add('beyond 30 % the MSE falls only marginally', 'MSE reduces only marginally beyond '
            '0.3N', task, f'N_s = N median {_fmt(m[0])} / {_fmt(m[1])} / {_fmt(m[2])} at 0.3 / '
            '0.4 / 0.5N', bool(min(m[1:]) >= m[0] / 2))
        a3, a4 = act[('N_s = N_a', 0.3)], act[('N_s = N_a', 0.4)]
        add('30 - 40 % as feedback and sensors suffice', 'N_s = N_a with 0.3N - 0.4N gives '
            'adequate performance', task, f'N_s = N_a: 0.3N {a3[0]} of {a3[2]} fail (median '
            f'{_fmt(a3[1])}), 0.4N {a4[0]} of {a4[2]} fail (median {_fmt(a4[1])})',
            a4[0] <= a4[2] / 10)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('dirs', nargs='+')
    ap.add_argument('--names', nargs='+')
    ap.add_argument('--json')
    args = ap.parse_args()
    names = args.names or args.dirs
    if len(names) != len(args.dirs):
        sys.exit('--names: one per directory')
    tables = {n: findings(load(Path(d))) for n, d in zip(names, args.dirs)}
    keys = []
    for rows in tables.values():
        for r in rows:
            if (r['finding'], r['task']) not in keys:
                keys.append((r['finding'], r['task']))
    head = '| finding (paper) | task | ' + ' | '.join(names) + ' |'
    print(head)
    print('|' + '---|' * (2 + len(names)))
    for f, t in keys:
        cells = []
        paper = ''
        for n in names:
            r = next((r for r in tables[n] if (r['finding'], r['task']) == (f, t)), None)
            paper = paper or (r['paper'] if r else '')
            cells.append('-' if r is None else
                         f"{'**yes**' if r['reproduced'] else '**no**'}: {r['measured']}")
        print(f'| {f} ({paper}) | {t} | ' + ' | '.join(cells) + ' |')
    if args.json:
        Path(args.json).write_text(json.dumps({'command': 'python bench/parametric_trends.py '
                                               + ' '.join(sys.argv[1:]), 'findings': tables},
                                              indent=1) + '\n')


if __name__ == '__main__':
    main()
