"""``origami-rc record|replay|bag ...``: recording, replaying and reading MCAP bags."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .args import real

__all__ = ['add_bag_parsers']


def _ros_list(values: list[str]) -> str:
    return '[' + ','.join(f"'{v}'" for v in values) + ']'


def cmd_record(args: argparse.Namespace) -> dict[str, Any]:
    from ..nodes import recorder
    ros = ['--ros-args', '-p', f'path:={args.path}', '-p', f'flush_period_s:={args.flush_period}',
           '-p', f'compression:={args.compression}']
    if args.topics:
        ros += ['-p', f'topics:={_ros_list(args.topics)}']
    code = recorder.main(ros)
    if code:
        raise SystemExit(code)
    return {'bag': args.path}


def cmd_replay(args: argparse.Namespace) -> dict[str, Any]:
    from ..nodes import player
    ros = ['--ros-args', '-p', f'bag:={args.path}', '-p', f'rate:={float(args.rate)}',
           '-p', f'lockstep:={str(args.lockstep).lower()}']
    if args.topics:
        ros += ['-p', f'topics:={_ros_list(args.topics)}']
    code = player.main(ros)
    if code:
        raise SystemExit(code)
    return {'bag': args.path}


def cmd_bag_info(args: argparse.Namespace) -> dict[str, Any]:
    from ..bag import BagReader, bag_summary
    with BagReader(args.path) as reader:
        info = bag_summary(reader)
    print(f"{info['path']}: {info['messages']} messages, {info['duration_s']:.3f} s "
          f"(sim time {info['start_s']:.3f} .. {info['end_s']:.3f} s)")
    width = max(len(t['topic']) for t in info['topics']) if info['topics'] else 0
    for t in info['topics']:
        print(f"  {t['topic']:<{width}}  {t['type']:<44} {t['count']:>9}  {', '.join(t['qos'])}")
    return info


def cmd_bag_export(args: argparse.Namespace) -> dict[str, Any]:
    from ..bag import export_bag
    files = export_bag(args.path, args.out_dir or f'{Path(args.path).name}_export',
                       csv_files=not args.no_csv)
    for f in files:
        print(f'wrote {f}')
    return {'files': [str(f) for f in files]}


def cmd_bag_plot(args: argparse.Namespace) -> dict[str, Any]:
    from ..bag.plot import plot_bag
    png = plot_bag(args.path, args.out or f'{Path(args.path).name}.png')
    print(f'wrote {png}')
    return {'plot': str(png)}


def cmd_bag_animate(args: argparse.Namespace) -> dict[str, Any]:
    from ..crawler.animation import animate_crawl_bag
    gif = animate_crawl_bag(args.path, args.out or f'{Path(args.path).name}.gif',
                            frame_period=args.frame_period, fps=args.fps,
                            anchors=args.anchors)
    print(f'wrote {gif}')
    return {'animation': str(gif)}


def cmd_bag_recover(args: argparse.Namespace) -> dict[str, Any]:
    from ..bag import recover_bag
    rep = recover_bag(args.path, args.out)
    for line in recovery_lines(rep):
        print(line)
    return dict(rep)


def recovery_lines(rep: dict[str, Any]) -> list[str]:
    """What ``bag recover`` kept and, exactly, what it could not keep."""
    lost = rep['messages_lost']
    lines = [f"recovered {rep['messages']} messages of {len(rep['topics'])} topics up to sim "
             f"time {rep['last_log_time_ns'] * 1e-9:.3f} s into {rep['output']}"]
    if rep['complete']:
        return lines + ['nothing was lost: the source is a closed bag whose CRCs all match']
    for d in rep['dropped_chunks']:
        what = (', '.join(f'{n} of {t}' for t, n in d['messages'].items()) if d['messages']
                else 'an unknown number of messages (their index is lost too)')
        n = sum(d['messages'].values()) if d['messages'] else '?'
        t0, t1 = (x * 1e-9 for x in d['log_time_ns'])
        lines.append(f"dropped {n} messages: the chunk at byte {d['offset']} (log time "
                     f"{t0:.3f}-{t1:.3f} s): its {d['reason']}: {what}")
    for s in rep['skipped']:
        lines.append(f"skipped bytes {s['offset']}-{s['offset'] + s['bytes']}: {s['reason']}")
    for r in rep['files']:
        if r['data_crc'] == 'mismatch' and not r['dropped_chunks'] and not r['skipped']:
            lines.append(f"{r['file']}: the data-section CRC does not match: bytes outside the "
                         'kept chunks were altered (every kept chunk matches its own CRC)')
        if r['summary'] in ('mismatch', 'damaged'):
            lines.append(f"{r['file']}: the summary (the index at the end) "
                         + ('does not match its CRC' if r['summary'] == 'mismatch'
                            else 'does not parse') + ': rebuilt from the data')
        if not r['closed']:
            lines.append(f"{r['file']}: the file was not closed (recorder killed?)")
    for c, k in rep['messages_without_definition'].items():
        lines.append(f'dropped {k} messages of {c}: its definition was in a lost part')
    lines.append('messages lost: ' + ('unknown (a stretch of unknown content was skipped: the '
                                      'end of a killed recording)' if lost is None else
                                      f'{lost}, exactly'))
    return lines


def add_bag_parsers(sub, add_json) -> None:
    p = sub.add_parser('record', help='record the project topics into an MCAP bag (recorder node)')
    p.add_argument('path', help='bag folder to create')
    p.add_argument('--topics', nargs='+', help='subset of topics (default: all project topics)')
    p.add_argument('--flush-period', type=real(0.01, 3600.0, unit='s'), default=1.0,
                   help='wall s between flushes to disk: the most a SIGKILL loses')
    p.add_argument('--compression', choices=('zstd', 'lz4', 'none'), default='zstd',
                   help='MCAP chunk compression (default zstd; docs/RECORDING.md)')
    add_json(p)
    p.set_defaults(func=cmd_record)

    p = sub.add_parser('replay', help='publish a bag back on DDS (player node)')
    p.add_argument('path')
    p.add_argument('--rate', type=real(0.0, 1e6), default=1.0,
                   help='sim s per wall s (0: unpaced)')
    p.add_argument('--lockstep', action='store_true',
                   help='take the simulator\'s place: sample k after the k-th command')
    p.add_argument('--topics', nargs='+', help='topics to replay (default: the simulator\'s)')
    add_json(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser('bag', help='read a recorded bag: info, export, plot, animate, recover')
    bsub = p.add_subparsers(dest='bag_command', required=True)
    q = bsub.add_parser('info', help='topics, types, counts, duration')
    q.add_argument('path')
    add_json(q)
    q.set_defaults(func=cmd_bag_info)
    q = bsub.add_parser('export', help='crease angles, outputs, targets as .npz and .csv')
    q.add_argument('path')
    q.add_argument('--out-dir')
    q.add_argument('--no-csv', action='store_true')
    add_json(q)
    q.set_defaults(func=cmd_bag_export)
    q = bsub.add_parser('plot', help='readout outputs against their targets, crease angles')
    q.add_argument('path')
    q.add_argument('--out', help='PNG file')
    add_json(q)
    q.set_defaults(func=cmd_bag_plot)
    q = bsub.add_parser('animate', help='top-view GIF of a recorded crawler run (sheet, anchors, '
                        'centroid track)')
    q.add_argument('path')
    q.add_argument('--out', help='GIF file (default BAG.gif)')
    q.add_argument('--frame-period', type=real(0.01, 60.0, unit='s'), default=0.2,
                   help='sim s between frames (the markers come every 0.1 s)')
    q.add_argument('--fps', type=real(1.0, 60.0), default=10.0)
    q.add_argument('--anchors', choices=('paper', 'grip'), default='paper',
                   help="the nodes an engaged anchor holds, as the run's simulator parameter "
                        "anchors (default paper: each row's centre node; grip: the whole row)")
    add_json(q)
    q.set_defaults(func=cmd_bag_animate)
    q = bsub.add_parser('recover', help='rebuild a complete bag from a killed or damaged one, '
                        'reporting exactly what it dropped')
    q.add_argument('path')
    q.add_argument('--out', help='new bag folder (default PATH.recovered)')
    add_json(q)
    q.set_defaults(func=cmd_bag_recover)
