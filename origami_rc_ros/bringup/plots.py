"""The figure of a bringup run: closed-loop outputs against their targets and the phase
portrait, from the task node's result file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ['plot_closed_loop']

def plot_closed_loop(task: str, npz: Path, png: Path, score: dict[str, Any] | None = None) -> Path:
    """Closed-loop output over DDS against the target: time series and phase portrait (for
    stability the target is shown from t = 0, the phase the output need not have)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    with np.load(npz, allow_pickle=False) as d:
        t, target, output, per = d['t'], d['target'], d['output'], d['mse']
    fig = plt.figure(figsize=(12, 4.5))
    grid = fig.add_gridspec(2, 3)
    for j in range(2):
        ax = fig.add_subplot(grid[j, :2])
        ax.plot(t, target[:, j], 'k--', lw=1, label='target')
        ax.plot(t, output[:, j], 'C3', lw=0.8, label='closed loop over DDS')
        ax.set_ylabel(f'$x_{j + 1}$')
        if score and score.get('fault_s'):   # the readout's bias while the sensors read 0
            start, length = score['fault_s']
            ax.axvspan(start, start + length, color='0.85', label='sensor and actuator failure')
            lo, hi = float(target[:, j].min()), float(target[:, j].max())
            ax.set_ylim(lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo))
        if j == 0:
            ax.legend(fontsize=7, loc='upper left')
    ax.set_xlabel('time [s]')
    ax = fig.add_subplot(grid[:, 2])
    ax.plot(target[:, 0], target[:, 1], 'k--', lw=1)
    shown = np.ones(len(t), dtype=bool)
    if score and score.get('fault_s'):     # phase portrait after the failure
        shown = t >= sum(score['fault_s'])
    ax.plot(output[shown, 0], output[shown, 1], 'C3', lw=0.8)
    title = f'{task}: MSE {float(np.linalg.norm(per)):.2e}'
    if score and 'recovered' in score:                  # the scenarios' verdict
        rt = score.get('recovery_time_s', score.get('recovered_by_s'))   # failure, stability
        title = (f"{task} ({score.get('pattern')}): "
                 + (f'recovered, {rt:.1f} s' if score.get('recovered') else 'not recovered'))
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png
