"""Paper-style figures of the tasks: time series with dashed targets and phase portraits."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .tasks import TaskResult

__all__ = ['plot_task']


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_task(result: TaskResult, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    a = result.arrays
    if result.name.startswith('pattern') or result.name == 'modulation':
        rows = (4 if 't_rest' in a else 3) if result.name == 'modulation' else 2
        fig = plt.figure(figsize=(13, 2.4 * rows + 0.5))
        grid = fig.add_gridspec(rows, 3)
        for j in range(2):
            ax = fig.add_subplot(grid[j, :2])
            tail = a['t_train'] > a['t_train'][-1] - 20
            ax.plot(a['t_train'][tail], a['target_train'][tail, j], 'k--', lw=1, label='target')
            ax.plot(a['t_train'][tail], a['output_train'][tail, j], 'C0', lw=0.8,
                    label='readout (teacher forced)')
            ax.plot(a['t_closed'], a['target_closed'][:, j], 'k--', lw=1)
            ax.plot(a['t_closed'], a['output_closed'][:, j], 'C3', lw=0.8, label='closed loop')
            ax.axvline(a['t_closed'][0], color='0.5', lw=0.5)
            ax.set_ylabel(f'$x_{j + 1}$')
            if j == 0:
                ax.legend(fontsize=7, loc='upper left', ncol=3)
        if rows >= 3:
            ax = fig.add_subplot(grid[2, :2])
            t_eps = np.concatenate([a['t_train'], a['t_closed']])[-len(a['epsilon']):]
            shown = t_eps > a['t_train'][-1] - 20          # the span of the rows above
            ax.plot(t_eps[shown], a['epsilon'][shown], 'C2')
            ax.set_ylabel(r'$\epsilon(t)$')
        if rows == 4:     # modulation from total rest against the phase-aligned target
            ax = fig.add_subplot(grid[3, :2])
            for j, colour in ((0, 'C3'), (1, 'C1')):
                ax.plot(a['t_rest'], a['target_rest'][:, j], 'k--', lw=1)
                ax.plot(a['t_rest'], a['output_rest'][:, j], colour, lw=0.8,
                        label=f'$x_{j + 1}$ from rest')
            ax.axvline(a['t_closed'][0], color='0.5', lw=0.5)
            lim = 1.5 * np.max(np.abs(a['target_rest']))    # not the start-up transient
            ax.set_ylim(-lim, lim)
            ax.legend(fontsize=7, loc='upper left', ncol=2)
            ax.set_ylabel('from rest')
        ax.set_xlabel('time [s]')
        ax = fig.add_subplot(grid[:, 2])
        ax.plot(a['target_closed'][:, 0], a['target_closed'][:, 1], 'k--', lw=1)
        ax.plot(a['output_closed'][:, 0], a['output_closed'][:, 1], 'C3', lw=0.8)
        ax.set_xlabel('$x_1$')
        ax.set_ylabel('$x_2$')
        m = result.metrics
        ax.set_title(f"closed loop, MSE {m.get('mse_modulated_combined', m['mse_combined']):.2e}",
                     fontsize=9)
    elif result.name == 'emulation' or result.name.startswith('emulation'):
        names = ['input u(t)', '2nd order', '10th order', 'Volterra']
        fig, axes = plt.subplots(4, 1, figsize=(11, 8), sharex=True)
        axes[0].plot(a['t'], a['u'], 'k')
        for j in range(3):
            axes[j + 1].plot(a['t'], a['target'][:, j], 'k--', lw=1)
            axes[j + 1].plot(a['t'], a['output'][:, j], 'C3', lw=0.8)
            axes[j + 1].set_ylabel(names[j + 1], fontsize=8)
            axes[j + 1].set_title(f"MSE {result.metrics['mse'][j]:.2e} "
                                  f"(NMSE {result.metrics['nmse'][j]:.2e})", fontsize=8)
        axes[0].set_ylabel(names[0], fontsize=8)
        axes[-1].set_xlabel('time [s]')
    else:
        fig, axes = plt.subplots(2, 1, figsize=(12, 5), sharex=True)
        for j in range(2):
            axes[j].plot(a['t'], a['output'][:, j], 'C3', lw=0.6)
            axes[j].set_ylabel(f'$x_{j + 1}$')
            if 'fail' in a:
                f = a['fail']
                if f.any():
                    axes[j].axvspan(a['t'][f][0], a['t'][f][-1], color='0.85',
                                    label='feedback and sensors zero (output = bias)')
                    lim = 1.5 * np.max(np.abs(a['output'][~f, j]))
                    axes[j].set_ylim(-lim, lim)   # during the outage z* is just the bias
                    if j == 0:
                        axes[j].legend(fontsize=7, loc='upper right')
        axes[-1].set_xlabel('time [s]')
        axes[0].set_title(result.name, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
