"""Figures of the information processing capacity, in the style of Dambre et al. (2012):
capacity per delay stacked by degree, and the total per degree against the bound N_s."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

__all__ = ['plot_capacity']

_COLOURS = ('#1f4e9c', '#d9822b', '#3a9c4a', '#b8312f', '#7d5ba6', '#8c6d31', '#c75d9e', '#555555')


def plot_capacity(summaries: Sequence[dict[str, Any]], path: str | Path,
                  labels: Sequence[str] | None = None, dpi: int = 90) -> Path:
    """One column per result (``CapacityResult.summary()`` dicts, e.g. read back from --json):
    top, capacity per oldest delay of the products, stacked by degree; bottom, the capacity per
    degree stacked into the total of each result, against its N_s."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = len(summaries)
    labels = list(labels) if labels else [_label(s) for s in summaries]
    fig = plt.figure(figsize=(3.4 * n + 1.4, 6.0))
    grid = fig.add_gridspec(2, n, height_ratios=(1.15, 1.0), hspace=0.45, wspace=0.28)
    top_max = max((sum(v[i] if i < len(v) else 0.0 for v in s['by_delay'].values())
                   for s in summaries for i in range(max(len(v) for v in s['by_delay'].values()))),
                  default=1.0)
    degrees = sorted({int(d) for s in summaries for d in s['per_degree']})
    # one delay axis for all columns: up to the oldest delay with capacity in any of them
    last = max((i for s in summaries for v in s['by_delay'].values()
                for i, x in enumerate(v) if x > 0), default=0)
    for j, (s, label) in enumerate(zip(summaries, labels)):
        ax = fig.add_subplot(grid[0, j])
        width = max(len(v) for v in s['by_delay'].values())
        bottom = [0.0] * width
        for d in degrees:
            v = list(s['by_delay'].get(str(d), []))
            v = v + [0.0] * (width - len(v))
            ax.bar(range(width), v, bottom=bottom, width=1.0, color=_COLOURS[(d - 1) % 8],
                   label=f'degree {d}', linewidth=0)
            bottom = [b + x for b, x in zip(bottom, v)]
        ax.set_xlim(-0.5, last + 3.5)
        ax.set_ylim(0, top_max * 1.05)
        ax.set_xlabel('oldest delay of the product [samples]', fontsize=8)
        if j == 0:
            ax.set_ylabel('capacity')
        ax.set_title(f"{label}\ntotal {s['total']:.1f} of N_s = {s['n_states']}", fontsize=9)
        if j == n - 1:
            ax.legend(fontsize=7, frameon=False)
    ax = fig.add_subplot(grid[1, :])
    for j, s in enumerate(summaries):
        bottom = 0.0
        for d in degrees:
            v = float(s['per_degree'].get(str(d), 0.0))
            ax.bar(j, v, bottom=bottom, width=0.55, color=_COLOURS[(d - 1) % 8],
                   label=f'degree {d}' if j == 0 else None)
            if v > 0.03 * s['n_states']:
                ax.text(j, bottom + v / 2, f'{v:.1f}', ha='center', va='center', fontsize=7,
                        color='white')
            bottom += v
        ax.hlines(s['n_states'], j - 0.35, j + 0.35, colors='k', linestyles='--', lw=1)
        ax.text(j + 0.3, bottom, f"{bottom:.1f} ({100 * bottom / s['n_states']:.0f} %)",
                va='bottom', fontsize=8)
    ax.set_xticks(range(n), labels, fontsize=8)
    ax.set_xlim(-0.6, n - 0.4 + 0.4)
    ax.set_ylabel('capacity per degree (dashed: N_s)')
    ax.legend(fontsize=7, frameon=False, loc='upper left', bbox_to_anchor=(1.0, 1.0))
    fig.savefig(path, dpi=dpi, bbox_inches='tight')
    plt.close(fig)
    return path


def _label(s: dict[str, Any]) -> str:
    info = s.get('info', {})
    design = info.get('design', {})
    geo = design.get('geometry', {})
    size = f"{geo.get('n', '?')}x{geo.get('m', '?')} " if geo else ''
    return f"{size}{info.get('boundary', '?')}, g = {info.get('gravity', '?'):g}" \
        if isinstance(info.get('gravity'), (int, float)) else f"{size}{info.get('boundary', '?')}"
