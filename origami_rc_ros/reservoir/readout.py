"""Linear readout z* = W^T [1 phi], trained by pseudo-inverse (paper) or ridge regression,
and saved/loaded as npz (no pickle) with everything needed to reuse it."""

from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..physics.errors import ParameterError

__all__ = ['Readout', 'fit_readout', 'mse', 'combined_mse', 'READOUT_FORMAT']

READOUT_FORMAT = 'origami_rc_ros.readout/1'


def fit_readout(states: np.ndarray, targets: np.ndarray, noise: float = 1e-3,
                ridge: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
    """W (1 + N_s, n_out) from states (M, N_s) and targets (M, n_out).

    White noise of amplitude ``noise`` (uniform in [-noise, noise]) is added to the states first
    (paper: robustness against numerical imperfection and sensor noise).  ``ridge`` = 0: the
    Moore-Penrose pseudo-inverse of [1 Phi] (paper); > 0: ridge regression that does not
    penalise the bias.
    """
    states = np.asarray(states, dtype=float)
    targets = np.asarray(targets, dtype=float)
    if targets.ndim == 1:
        targets = targets[:, None]
    if states.ndim != 2 or len(states) != len(targets) or len(states) == 0:
        raise ParameterError('states', states.shape, f'(M, N_s) with M = {len(targets)} > 0 rows')
    if not (np.isfinite(noise) and noise >= 0):
        raise ParameterError('noise', noise, '>= 0')
    if not (np.isfinite(ridge) and ridge >= 0):
        raise ParameterError('ridge', ridge, '>= 0')
    rng = rng or np.random.default_rng(0)
    phi = states + (rng.uniform(-noise, noise, states.shape) if noise > 0 else 0.0)
    a = np.hstack([np.ones((len(phi), 1)), phi])
    if ridge == 0:
        return np.linalg.pinv(a) @ targets
    # centre so the bias is unpenalised, then solve the regularised normal equations
    mean = phi.mean(axis=0)
    zc = targets.mean(axis=0)
    pc = phi - mean
    w = np.linalg.solve(pc.T @ pc + ridge * np.eye(pc.shape[1]), pc.T @ (targets - zc))
    return np.vstack([zc - mean @ w, w])


def mse(target: np.ndarray, output: np.ndarray) -> np.ndarray:
    """Paper eq. (MSE): mean over the M steps, per output."""
    target = np.asarray(target, dtype=float).reshape(len(target), -1)
    output = np.asarray(output, dtype=float).reshape(len(output), -1)
    return np.mean((target - output) ** 2, axis=0)


def combined_mse(per_output: np.ndarray) -> float:
    """Several outputs are combined by the Euclidean norm of their MSEs (paper: 'a norm')."""
    return float(np.linalg.norm(np.asarray(per_output, dtype=float)))


@dataclass
class Readout:
    """Trained readout weights plus the design, crease ids and seeds they belong to."""

    weights: np.ndarray                   # (1 + N_s, n_out), (1 + 2 N_s, n_out) with a delay
    layout: dict                          # ReservoirLayout.to_dict()
    design: dict                          # DesignConfig.to_dict()
    task: str = ''
    meta: dict = field(default_factory=dict)
    delay_steps: int = 0                  # > 0: the states are [phi_k, phi_(k-d)] (crawler)

    def output(self, phi: np.ndarray) -> np.ndarray:
        return self.weights[0] + np.asarray(phi) @ self.weights[1:]

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        header = {'format': READOUT_FORMAT, 'version': __version__, 'task': self.task,
                  'layout': self.layout, 'design': self.design, 'meta': self.meta,
                  'delay_steps': int(self.delay_steps)}
        tmp = path.with_name(path.name + '.tmp.npz')
        np.savez(tmp, weights=self.weights, header=np.array(json.dumps(header)))
        tmp.replace(path)    # never leave a half-written weights file under the real name
        return path

    @classmethod
    def load(cls, path: str | Path, design: dict | None = None,
             layout: dict | None = None) -> Readout:
        """Loads weights; with ``design``/``layout`` given, refuses weights made for another."""
        path = Path(path)
        if not path.is_file():
            raise ParameterError('weights', str(path), 'an existing .npz readout file')
        try:
            data = np.load(path, allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise ValueError('not an .npz archive')
            with data as npz:
                weights = np.array(npz['weights'], dtype=float)
                header = json.loads(str(npz['header']))
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile,
                zlib.error) as exc:       # a truncated or foreign file: refused, never a crash
            raise ParameterError('weights', str(path), f'a readout file written by '
                                 f'origami-rc ({exc.__class__.__name__}: {exc})') from None
        if not isinstance(header, dict) or header.get('format') != READOUT_FORMAT:
            raise ParameterError('weights.format', header.get('format') if isinstance(header, dict)
                                 else type(header).__name__, repr(READOUT_FORMAT))
        lay = header.get('layout')
        if not isinstance(lay, dict) or not isinstance(header.get('design'), dict) \
                or 'sensor_ids' not in lay or 'n_outputs' not in lay:
            raise ParameterError('weights.header', 'incomplete', 'a header with layout and design')
        n_s = len(lay['sensor_ids'])
        delay_steps = header.get('delay_steps', 0)
        if not isinstance(delay_steps, int) or delay_steps < 0:
            raise ParameterError('weights.delay_steps', delay_steps, 'an integer >= 0')
        n_states = n_s * (2 if delay_steps else 1)
        if weights.shape != (1 + n_states, lay['n_outputs']):
            raise ParameterError('weights.shape', weights.shape,
                                 f'(1 + N_s{" x 2 (delayed copy)" if delay_steps else ""}, '
                                 f'n_outputs) = {(1 + n_states, lay["n_outputs"])}')
        if not np.all(np.isfinite(weights)):
            raise ParameterError('weights', 'contains NaN/Inf', 'finite readout weights')
        if design is not None and header['design'] != design:
            diff = sorted(k for k in set(design) | set(header['design'])
                          if design.get(k) != header['design'].get(k))
            raise ParameterError('weights.design', f'made for another design (differs in {diff})',
                                 'weights trained on this design')
        if layout is not None and lay != layout:
            diff = sorted(k for k in set(layout) | set(lay) if layout.get(k) != lay.get(k))
            raise ParameterError('weights.layout',
                                 f'made for another crease layout (differs in {diff})',
                                 'weights trained with this layout')
        return cls(weights=weights, layout=lay, design=header['design'],
                   task=header.get('task', ''), meta=header.get('meta', {}),
                   delay_steps=delay_steps)
