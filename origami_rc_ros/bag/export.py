"""Arrays from a bag: crease angles, readout outputs, targets; written as .npz and CSV."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from .errors import BagError
from .reader import BagReader

__all__ = ['bag_arrays', 'export_bag', 'bag_summary', 'check_topic_types', 'stamp_seconds']

# the project's topics as a bag holds them (fully qualified, recorded in the root namespace)
JOINT_STATES = '/joint_states'
READOUT = '/origami/readout_output'
TEACHER = '/origami/teacher'
SCORE = '/origami/task_score'
BODY_POSE = '/crawler/body_pose'
ANCHORS = '/gait/anchor_commands'
CRAWLER_STATE = '/gait/crawler_state'
# the type each exported topic must have (a bag's own type for a topic is never trusted)
EXPORTED = {JOINT_STATES: 'sensor_msgs/msg/JointState',
            READOUT: 'origami_rc_ros/msg/ReadoutOutput',
            TEACHER: 'origami_rc_ros/msg/TeacherSignal', SCORE: 'origami_rc_ros/msg/TaskScore',
            BODY_POSE: 'geometry_msgs/msg/PoseStamped', ANCHORS: 'origami_rc_ros/msg/AnchorState',
            CRAWLER_STATE: 'origami_rc_ros/msg/CrawlerState'}


def stamp_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def check_topic_types(reader: BagReader, expected: dict[str, str]) -> None:
    """BagError if a topic of ``expected`` is in the bag with another type than the
    project's (what a reader decodes is never taken from the bag's type name alone)."""
    for t in reader.topics():
        if t.topic in expected and t.msgtype != expected[t.topic]:
            raise BagError(f'{reader.path}: {t.topic} is of type {t.msgtype}; it is read as '
                           f'{expected[t.topic]} (the project\'s type for that topic)')


def bag_summary(reader: BagReader) -> dict[str, Any]:
    """Topics, types, counts and time span of a bag (what ``origami-rc bag info`` prints)."""
    return {'path': str(reader.path), 'messages': reader.message_count,
            'start_s': reader.start_ns * 1e-9, 'end_s': reader.end_ns * 1e-9,
            'duration_s': (reader.end_ns - reader.start_ns) * 1e-9,
            'topics': [{'topic': t.topic, 'type': t.msgtype, 'count': t.count,
                        'qos': [q.reliability.name.lower() + '/' + q.durability.name.lower()
                                + f'/depth {q.depth}' for q in t.offered_qos]}
                       for t in sorted(reader.topics(), key=lambda t: t.topic)]}


def bag_arrays(reader: BagReader) -> dict[str, dict[str, np.ndarray]]:
    """{'crease_angles': t, names, position, velocity; 'outputs': step, t, output, closed_loop;
    'targets': step, t, teacher, reference, input, phase; 'score': ...; the crawler's
    'body_pose': t, position, heading; 'anchors': t, anchored, grip_strength; 'crawler_state':
    t, x, y, heading, forward_velocity, distance, gait_phase, cycles} for what the bag holds."""
    js_t, js_pos, js_vel, names = [], [], [], None
    out_step, out_t, out_z, out_closed = [], [], [], []
    tg_step, tg_t, tg_teacher, tg_ref, tg_in, tg_phase = [], [], [], [], [], []
    score = None
    pose_t, pose_p, pose_h = [], [], []
    an_t, an_on, an_g = [], [], []
    cs_rows: list[list[float]] = []
    check_topic_types(reader, EXPORTED)
    for topic, _, msg in reader.messages(list(EXPORTED)):
        if topic == JOINT_STATES:
            names = list(msg.name) if names is None else names
            js_t.append(stamp_seconds(msg.header.stamp))
            js_pos.append(np.asarray(msg.position, dtype=float))
            js_vel.append(np.asarray(msg.velocity, dtype=float))
        elif topic == READOUT:
            out_step.append(int(msg.step))
            out_t.append(stamp_seconds(msg.header.stamp))
            out_z.append(np.asarray(msg.output, dtype=float))
            out_closed.append(bool(msg.closed_loop))
        elif topic == TEACHER:
            tg_step.append(int(msg.step))
            tg_t.append(stamp_seconds(msg.header.stamp))
            tg_teacher.append(np.asarray(msg.teacher, dtype=float))
            tg_ref.append(np.asarray(getattr(msg, 'reference', []), dtype=float))
            tg_in.append(np.asarray(msg.input, dtype=float))
            tg_phase.append(int(msg.phase))
        elif topic == BODY_POSE:
            pose_t.append(stamp_seconds(msg.header.stamp))
            p = msg.pose.position
            pose_p.append((p.x, p.y, p.z))
            pose_h.append(2 * np.arctan2(msg.pose.orientation.z, msg.pose.orientation.w))
        elif topic == ANCHORS:
            an_t.append(stamp_seconds(msg.header.stamp))
            an_on.append(np.asarray(msg.anchored, dtype=bool))
            an_g.append(np.asarray(msg.grip_strength, dtype=float))
        elif topic == CRAWLER_STATE:
            cs_rows.append([stamp_seconds(msg.header.stamp), msg.x, msg.y, msg.heading,
                            msg.forward_velocity, msg.distance, msg.gait_phase, msg.cycles])
        elif topic == SCORE and msg.final:
            score = {'task': np.array(msg.task), 'mse': np.asarray(msg.mse, dtype=float),
                     'mse_combined': np.array(msg.mse_combined),
                     'steps_scored': np.array(msg.steps_scored)}
    res: dict[str, dict[str, np.ndarray]] = {}
    if js_t:
        res['crease_angles'] = {'t': np.array(js_t), 'names': np.array(names),
                                'position': np.stack(js_pos), 'velocity': _stack(js_vel)}
    if out_step:
        res['outputs'] = {'step': np.array(out_step), 't': np.array(out_t),
                          'output': np.stack(out_z), 'closed_loop': np.array(out_closed)}
    if tg_step:
        res['targets'] = {'step': np.array(tg_step), 't': np.array(tg_t),
                          'teacher': _stack(tg_teacher), 'reference': _stack(tg_ref),
                          'input': _stack(tg_in), 'phase': np.array(tg_phase)}
    if pose_t:
        res['body_pose'] = {'t': np.array(pose_t), 'position': np.array(pose_p),
                            'heading': np.array(pose_h)}
    if an_t:
        res['anchors'] = {'t': np.array(an_t), 'anchored': np.stack(an_on),
                          'grip_strength': _stack(an_g)}
    if cs_rows:
        cs = np.array(cs_rows)
        res['crawler_state'] = {k: cs[:, i] for i, k in enumerate(
            ('t', 'x', 'y', 'heading', 'forward_velocity', 'distance', 'gait_phase', 'cycles'))}
    if score is not None:
        res['score'] = score
    return res


def _stack(rows: list[np.ndarray]) -> np.ndarray:
    """Rows of equal length as a 2-D array; ragged rows (empty in some phases) padded with NaN."""
    width = max((len(r) for r in rows), default=0)
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


def export_bag(path: str | Path, out_dir: str | Path, csv_files: bool = True) -> list[Path]:
    """Writes <name>.npz per array group (and .csv with a header row) into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    with BagReader(path) as reader:
        groups = bag_arrays(reader)
    for name, arrays in groups.items():
        p = out / f'{name}.npz'
        np.savez(p, **arrays)
        written.append(p)
        if csv_files and name != 'score':
            written.append(_write_csv(out / f'{name}.csv', name, arrays))
    return written


def _write_csv(path: Path, name: str, arrays: dict[str, np.ndarray]) -> Path:
    cols: list[tuple[str, np.ndarray]] = []
    for key, a in arrays.items():
        if key == 'names':
            continue
        if a.ndim == 1:
            cols.append((key, a))
        elif a.shape[1]:           # (the crawler's crease velocities are empty: no column)
            names = arrays.get('names')
            labels = list(names) if names is not None and len(names) == a.shape[1] \
                else [str(j) for j in range(a.shape[1])]
            cols.extend((f'{key}.{lab}', a[:, j]) for j, lab in enumerate(labels))
    with path.open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow([c for c, _ in cols])
        for i in range(len(cols[0][1]) if cols else 0):
            w.writerow([repr(float(a[i])) if a.dtype.kind == 'f'
                        else int(a[i]) if a.dtype.kind in 'biu'
                        else a[i] for _, a in cols])
    return path
