"""Figures of the parametric studies in the style of the paper's Figs. 5 - 7."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .plots import _plt

__all__ = ['plot_groups', 'plot_geometry', 'plot_actuators', 'plot_study']


def plot_groups(rows: list[dict[str, Any]], path: str | Path, title: str = '') -> Path:
    """Fig. 5: per group the mean MSE (bar), mean +- std (circles) and the extremes
    (horizontal bars) over the designs that did not fail; failures written above."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    tasks = list(dict.fromkeys(r['task'] for r in rows))
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 4.2), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        rs = [r for r in rows if r['task'] == task]
        for i, r in enumerate(rs):
            if r['mean'] is not None:
                ax.bar(i, r['mean'], color='C0', alpha=0.6, width=0.6)
                lo = max(r['mean'] - r['std'], r['min'])
                ax.plot([i, i], [lo, r['mean'] + r['std']], 'o', color='k', ms=4, mfc='none')
                ax.hlines([r['min'], r['max']], i - 0.2, i + 0.2, color='k', lw=1)
                ax.vlines(i, r['min'], r['max'], color='k', lw=0.5)
            top = r['max'] if r['max'] is not None else 1.0
            ax.annotate(f"{r['failed']}/{r['n']} failed", (i, top), textcoords='offset points',
                        xytext=(0, 6), ha='center', fontsize=7)
        ax.set_yscale('log')
        ax.set_xticks(range(len(rs)), [r['group'] for r in rs], rotation=30, ha='right',
                      fontsize=8)
        ax.set_ylabel('closed-loop MSE')
        ax.set_title(task.replace('_', ' '))
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_geometry(results: list[dict[str, Any]], path: str | Path) -> Path:
    """Fig. 6: log10 MSE over (a/b, gamma) at each fold angle theta; failed designs white."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    thetas = sorted({r['theta_deg'] for r in results})
    ratios = sorted({r['a_over_b'] for r in results})
    gammas = sorted({r['gamma_deg'] for r in results})
    grids = []
    for theta in thetas:
        g = np.full((len(gammas), len(ratios)), np.nan)
        for r in results:
            if r['theta_deg'] == theta and not r['failed']:
                g[gammas.index(r['gamma_deg']), ratios.index(r['a_over_b'])] = \
                    np.log10(r['mse_combined'])
        grids.append(g)
    finite = np.concatenate([g[np.isfinite(g)] for g in grids]) if grids else np.zeros(0)
    vmin, vmax = (finite.min(), finite.max()) if len(finite) else (-8, 0)
    fig, axes = plt.subplots(1, len(thetas), figsize=(4.6 * len(thetas), 4.0), squeeze=False)
    im = None
    for ax, theta, g in zip(axes[0], thetas, grids):
        im = ax.pcolormesh(_edges(ratios), _edges(gammas), np.ma.masked_invalid(g),
                           cmap='viridis', vmin=vmin, vmax=vmax, shading='flat')
        ax.set_xlabel('a / b')
        ax.set_ylabel('sector angle $\\gamma$ [deg]')
        ax.set_title(f'$\\theta$ = {theta:g} deg ({int(np.isnan(g).sum())} of {g.size} failed)')
    if im is not None:
        fig.colorbar(im, ax=axes[0].tolist(), label='log10 closed-loop MSE (white: failed)')
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _edges(values: list[float]) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def plot_actuators(rows: list[dict[str, Any]], path: str | Path) -> Path:
    """Fig. 7: MSE (mean, min - max) against the feedback fraction, N_s = N and N_s = N_a."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    tasks = list(dict.fromkeys(r['task'] for r in rows))
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 4.0), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for k, label in enumerate(('N_s = N', 'N_s = N_a')):
            rs = [r for r in rows if r['task'] == task and r['group'].startswith(label + ',')
                  and r['mean'] is not None]
            x = np.array([float(r['group'].split(', ')[1].rstrip('N')) for r in rs])
            mean = np.array([r['mean'] for r in rs])
            off = (k - 0.5) * 0.01
            ax.errorbar(x + off, mean, yerr=[mean - np.array([r['min'] for r in rs]),
                                             np.array([r['max'] for r in rs]) - mean],
                        fmt='o-', capsize=3, color=f'C{k}', label=f'${label}$')
            for xi, r in zip(x, rs):
                if r['failed']:
                    ax.annotate(f"{r['failed']} failed", (xi + off, r['max']), fontsize=7,
                                textcoords='offset points', xytext=(0, 5), ha='center',
                                color=f'C{k}')
        ax.set_yscale('log')
        ax.set_xlabel('feedback creases / N')
        ax.set_ylabel('closed-loop MSE')
        ax.set_title(task.replace('_', ' '))
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_study(study: str, results: list[dict[str, Any]], rows: list[dict[str, Any]],
               path: str | Path) -> Path:
    if study == 'geometry':
        return plot_geometry(results, path)
    if study == 'actuators':
        return plot_actuators(rows, path)
    return plot_groups(rows, path, title=f'parametric study: {study}')
