"""Figures of a crawler run: the feedback outputs against their targets, the body position
against time, and snapshots of the peristaltic wave along the body (paper Fig. 7 c, d)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import OrigamiError

__all__ = ['plot_crawl', 'plot_crawl_bag', 'wave_profile', 'aligned_targets']


def aligned_targets(t: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The gait targets shifted to the phase of the run ``z`` (a gait from rest has its own
    phase): least squares of z1 over its last period on sin and cos."""
    from ..reservoir.targets import PATTERNS, limit_cycle_period
    from .gait import GAIT_PATTERN
    period = limit_cycle_period(GAIT_PATTERN)
    w = 2 * np.pi / period
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    last = min(len(t), int(round(period / dt)))
    a, b = np.linalg.lstsq(np.column_stack([np.sin(w * t[-last:]), np.cos(w * t[-last:])]),
                           z[-last:, 0], rcond=None)[0]
    return PATTERNS[GAIT_PATTERN](t + np.arctan2(b, a) / w)


def wave_profile(phi: np.ndarray, ref: np.ndarray, crease_y: np.ndarray,
                 decimals: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Folding along the body: for each distinct crease position y (rounded to 0.1 mm), the
    mean over its creases of |phi - pi| - |ref - pi| [rad] (> 0: more folded than at rest).
    phi (n_samples, n_creases).  Returns (y positions, profile (n_samples, n_positions))."""
    key = np.round(crease_y, decimals)
    ys = np.unique(key)
    fold = np.abs(phi - np.pi) - np.abs(ref[None, :len(key)] - np.pi)
    return ys, np.stack([fold[:, key == y].mean(axis=1) for y in ys], axis=1)


def plot_crawl(path: str | Path, t: np.ndarray, z: np.ndarray, target: np.ndarray,
               centroid: np.ndarray, anchored: np.ndarray, phi: np.ndarray, ref: np.ndarray,
               crease_y: np.ndarray, period: float, title: str = '') -> Path:
    """t (n,), z and target (n, 2), centroid (n, 3), anchored (n, n_anchors),
    phi (n, n_creases)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 2, figsize=(13, 7.5))
    ax = axes[0, 0]
    for j, c in enumerate(('C0', 'C3')):
        ax.plot(t, target[:, j], 'k--', lw=0.8, label='target' if j == 0 else None)
        ax.plot(t, z[:, j], c, lw=0.9, label=f'$z_{j + 1}$ (closed loop)')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('feedback output')
    ax.legend(loc='upper right', fontsize=8)
    ax.set_title('reservoir outputs against the targets')
    ax = axes[0, 1]
    ax.plot(t, 1e3 * (centroid[:, 1] - centroid[0, 1]), 'C2', label='forward (y)')
    ax.plot(t, 1e3 * (centroid[:, 0] - centroid[0, 0]), 'C7', lw=0.8, label='sideways (x)')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('body centroid displacement [mm]')
    ax.legend(loc='upper left', fontsize=8)
    ax.set_title('body position')
    ax = axes[1, 0]
    n_a = anchored.shape[1]
    ax.imshow(anchored.T, aspect='auto', cmap='Greys', interpolation='nearest',
              extent=(t[0], t[-1], n_a - 0.5, -0.5))
    ax.set_xlabel('t [s]')
    ax.set_ylabel('anchor (left rows 0..8, right rows 0..8)')
    ax.set_title('anchors engaged (black)')
    ax = axes[1, 1]
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    k_end = len(t) - 1
    k0 = max(0, k_end - int(round(period / dt)))
    ys, prof = wave_profile(phi[k0:k_end + 1], ref, crease_y)
    cmap = plt.get_cmap('viridis')
    for i, k in enumerate(np.linspace(0, k_end - k0, 8, endpoint=False).astype(int)):
        ax.plot(1e3 * ys, prof[k], color=cmap(i / 8), marker='.',
                label=f't = {t[k0 + k]:.1f} s')
    ax.axhline(0, color='0.5', lw=0.5)
    ax.set_xlabel('position along the body y [mm] (head at large y)')
    ax.set_ylabel('folding vs rest [rad]')
    ax.legend(fontsize=7, ncol=2)
    ax.set_title('peristaltic wave: snapshots over the last cycle')
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_crawl_bag(arrays: dict, path: str | Path, title: str = '') -> Path:
    """The same figure from a recorded crawler run (``bag.export.bag_arrays``): the closed-loop
    span of the bag (every stream is lined up by step, the samples' stamps (k + 1/2) dt)."""
    from ..reservoir.targets import limit_cycle_period
    from .gait import GAIT_PATTERN
    from .robot import build_crawler
    for key in ('crease_angles', 'outputs', 'body_pose', 'anchors'):
        if key not in arrays:
            raise OrigamiError(f'the bag has no {key} (not a recorded crawler run)')
    ca, out, pose, an = (arrays[k] for k in ('crease_angles', 'outputs', 'body_pose', 'anchors'))
    closed = out['closed_loop']
    steps = out['step'][closed]
    dt = float(np.median(np.diff(ca['t']))) if len(ca['t']) > 1 else 1e-3
    k_of = np.round(ca['t'] / dt - 0.5).astype(np.int64)
    row = {int(k): i for i, k in enumerate(k_of)}
    keep = np.array([int(k) in row for k in steps])
    steps = steps[keep]
    idx = np.array([row[int(k)] for k in steps])
    names = [str(n) for n in ca['names']]
    crawler = build_crawler()
    phi = np.full((len(idx), crawler.model.n_creases), np.pi)
    cols = [int(n[7:]) for n in names]
    phi[:, cols] = ca['position'][idx]
    t = (steps + 0.5) * dt
    z = out['output'][closed][keep]
    # the anchors' decision for step k + 1 is made from sample k
    a_k = np.round(an['t'] / dt).astype(np.int64) - 1
    a_row = {int(k): i for i, k in enumerate(a_k)}
    anchored = np.array([an['anchored'][a_row[int(k)]] if int(k) in a_row
                         else np.zeros(an['anchored'].shape[1], dtype=bool) for k in steps])
    p_row = {int(k): i for i, k in enumerate(np.round(pose['t'] / dt - 0.5).astype(np.int64))}
    centroid = np.array([pose['position'][p_row[int(k)]] for k in steps])
    period = limit_cycle_period(GAIT_PATTERN)
    return plot_crawl(path, t, z, aligned_targets(t, z), centroid, anchored, phi, phi[0],
                      crawler.crease_y(), period, title=title)
