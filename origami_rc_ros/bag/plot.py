"""The task plot drawn from a bag: readout outputs against their targets, some crease angles."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .reader import BagReader
from .export import bag_arrays

__all__ = ['plot_bag']


def plot_bag(path: str | Path, png: str | Path) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    with BagReader(path) as reader:
        arrays = bag_arrays(reader)
    out, tg, ca = arrays.get('outputs'), arrays.get('targets'), arrays.get('crease_angles')
    n_out = out['output'].shape[1] if out is not None else 0
    fig, axes = plt.subplots(n_out + 1, 1, figsize=(11, 2.2 * (n_out + 1)), sharex=True,
                             squeeze=False)
    axes = axes[:, 0]
    if out is not None:
        ref = {}
        if tg is not None and tg['reference'].size:
            ref = {int(k): r for k, r in zip(tg['step'], tg['reference'])}
        target = np.array([ref.get(int(k), np.full(n_out, np.nan)) for k in out['step']])
        for j in range(n_out):
            ax = axes[j]
            ax.plot(out['t'], target[:, j], 'k--', lw=1, label='target (TeacherSignal.reference)')
            closed = out['closed_loop']
            ax.plot(out['t'][~closed], out['output'][~closed, j], 'C0.', ms=1, label='open loop')
            ax.plot(out['t'][closed], out['output'][closed, j], 'C3.', ms=1, label='closed loop')
            ax.set_ylabel(f'$z_{j + 1}$')
            if j == 0:
                ax.legend(fontsize=7, loc='upper left', markerscale=6)
    if ca is not None:
        ax = axes[-1]
        for i in range(min(4, ca['position'].shape[1])):
            ax.plot(ca['t'], np.degrees(ca['position'][:, i]), lw=0.7, label=str(ca['names'][i]))
        ax.set_ylabel('fold angle [deg]')
        ax.legend(fontsize=7, loc='upper left')
    axes[-1].set_xlabel('sim time [s]')
    score = arrays.get('score')
    title = f'{Path(path).name}'
    if score is not None:
        title += f": {score['task']} closed-loop MSE {float(score['mse_combined']):.3e}"
    axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    png = Path(png)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png
