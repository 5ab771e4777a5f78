"""Which creases are inputs, feedback (by output group) and sensors, and their fixed weights.

Paper Table 1: N_s = N sensors, 0.3 N feedback creases, 0.15 N input creases (disjoint), drawn
at random.  Input and feedback creases move their rest angle to ``phi0 + W tanh(signal)``;
the weights are fixed before training.  |W| is kept below the crease's margin
``min(phi0, 2 pi - phi0, |pi - phi0|)`` so the actuated rest angle stays inside (0, 2 pi) and
on its side of flat (a valley stays a valley: "consistent with the folding angle assignment").
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..physics.errors import ParameterError

__all__ = ['ReservoirLayout', 'draw_layout', 'weight_margin']


def weight_margin(rest_angles: np.ndarray) -> np.ndarray:
    """Largest |W| [rad] per crease that keeps phi0 + W tanh(.) in (0, 2 pi) and off flat."""
    phi0 = np.asarray(rest_angles, dtype=float)
    return np.minimum(np.minimum(phi0, 2 * np.pi - phi0), np.abs(np.pi - phi0))


@dataclass(frozen=True)
class ReservoirLayout:
    """Crease roles (crease ids) and fixed weights of one origami reservoir."""

    n_creases: int
    input_ids: tuple[int, ...]
    feedback_ids: tuple[int, ...]
    feedback_group: tuple[int, ...]      # output index driving each feedback crease
    sensor_ids: tuple[int, ...]
    w_in: tuple[float, ...]              # rad, per input crease
    w_fb: tuple[float, ...]              # rad, per feedback crease
    n_outputs: int
    seed: int | None = None

    @property
    def actuated_ids(self) -> np.ndarray:
        """Input creases first, then feedback creases (the actuation command order)."""
        return np.array(self.input_ids + self.feedback_ids, dtype=np.int64)

    def validate(self, rest_angles: np.ndarray) -> None:
        n = self.n_creases
        for name in ('input_ids', 'feedback_ids', 'sensor_ids'):
            ids = np.asarray(getattr(self, name), dtype=np.int64)
            if ids.size and (ids.min() < 0 or ids.max() >= n):
                raise ParameterError(f'layout.{name}', ids.tolist(), f'crease ids in [0, {n - 1}]')
            if len(np.unique(ids)) != len(ids):
                raise ParameterError(f'layout.{name}', ids.tolist(), 'distinct crease ids')
        both = set(self.input_ids) & set(self.feedback_ids)
        if both:
            raise ParameterError('layout.feedback_ids', sorted(both),
                                 'creases that are not also input creases')
        if len(self.feedback_group) != len(self.feedback_ids):
            raise ParameterError('layout.feedback_group', len(self.feedback_group),
                                 'one output index per feedback crease '
                                 f'({len(self.feedback_ids)})')
        if self.feedback_group and (min(self.feedback_group) < 0
                                    or max(self.feedback_group) >= self.n_outputs):
            raise ParameterError('layout.feedback_group', list(self.feedback_group),
                                 f'output indices in [0, {self.n_outputs - 1}]')
        if len(self.w_in) != len(self.input_ids) or len(self.w_fb) != len(self.feedback_ids):
            raise ParameterError('layout.w_in/w_fb', (len(self.w_in), len(self.w_fb)),
                                 'one weight per input / feedback crease')
        if not self.sensor_ids:
            raise ParameterError('layout.sensor_ids', [], 'at least one sensor crease')
        margin = weight_margin(rest_angles)
        for ids, ws, name in ((self.input_ids, self.w_in, 'w_in'),
                              (self.feedback_ids, self.w_fb, 'w_fb')):
            for k, w in zip(ids, ws):
                if not np.isfinite(w) or abs(w) >= margin[k]:
                    raise ParameterError(f'layout.{name}[crease {k}]', w,
                                         f'|W| < {margin[k]:.4f} rad (keeps phi0 + W tanh(.) in '
                                         '(0, 2 pi) and on its side of flat)')

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> ReservoirLayout:
        tuples = ('input_ids', 'feedback_ids', 'feedback_group', 'sensor_ids', 'w_in', 'w_fb')
        return cls(**{k: (tuple(v) if k in tuples else v) for k, v in data.items()})


def _fraction(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise ParameterError(name, value, '[0, 1] (fraction of the N creases)')
    return float(value)


def draw_layout(rest_angles: np.ndarray, n_outputs: int = 2, feedback_fraction: float = 0.3,
                input_fraction: float = 0.0, sensors: str | float | list[int] = 'all',
                w_in: float = 0.5, w_fb: float = 0.5, seed: int = 0,
                feedback_ids: list[int] | None = None, input_ids: list[int] | None = None,
                groups: list[int] | None = None) -> ReservoirLayout:
    """Draws a layout at random (seeded) or takes explicit crease ids.

    ``sensors``: 'all' (N_s = N), 'actuated' (the input and feedback creases, N_s = N_a), a
    fraction of N drawn at random, or explicit ids.  Feedback creases are split into
    ``n_outputs`` equal groups in draw order unless ``groups`` gives each one's output index.
    Weights: |W| = w * U(0.5, 1) with a random sign per crease, fixed by the seed.
    """
    rest = np.asarray(rest_angles, dtype=float)
    n = len(rest)
    fb_frac = _fraction('feedback_fraction', feedback_fraction)
    in_frac = _fraction('input_fraction', input_fraction)
    if fb_frac + in_frac > 1.0:
        raise ParameterError('feedback_fraction + input_fraction', fb_frac + in_frac,
                             '<= 1 (the two sets are disjoint)')
    if isinstance(n_outputs, bool) or not isinstance(n_outputs, (int, np.integer)) \
            or n_outputs < 1:
        raise ParameterError('n_outputs', n_outputs, 'an integer >= 1')
    rng = np.random.default_rng(seed)
    order = rng.permutation(n)
    if feedback_ids is None:
        n_fb = int(round(fb_frac * n))
        fb = [int(k) for k in order[:n_fb]]
    else:
        fb = [int(k) for k in feedback_ids]
    if input_ids is None:
        n_in = int(round(in_frac * n))
        rest_order = [int(k) for k in order if int(k) not in set(fb)]
        inp = rest_order[:n_in]
    else:
        inp = [int(k) for k in input_ids]
    if groups is None:
        if fb and len(fb) < n_outputs:
            raise ParameterError('n_outputs', n_outputs,
                                 f'<= the number of feedback creases ({len(fb)})')
        grp = [int(i * n_outputs // max(len(fb), 1)) for i in range(len(fb))]
    else:
        grp = [int(g) for g in groups]
    if isinstance(sensors, str):
        if sensors == 'all':
            sens = list(range(n))
        elif sensors == 'actuated':
            sens = sorted(inp + fb)
        else:
            raise ParameterError('sensors', sensors, "'all', 'actuated', a fraction or crease ids")
    elif isinstance(sensors, (int, float)) and not isinstance(sensors, bool):
        frac = _fraction('sensors', sensors)
        sens = sorted(int(k) for k in rng.permutation(n)[:max(1, int(round(frac * n)))])
    else:
        sens = [int(k) for k in sensors]
    for ids, name in ((fb, 'layout.feedback_ids'), (inp, 'layout.input_ids'),
                      (sens, 'layout.sensor_ids')):
        bad = [k for k in ids if not 0 <= k < n]
        if bad:
            raise ParameterError(name, bad, f'crease ids in [0, {n - 1}]')
    margin = weight_margin(rest)

    def weights(ids, scale, name):
        if not np.isfinite(scale) or scale < 0:
            raise ParameterError(name, scale, '>= 0 rad')
        mags = scale * rng.uniform(0.5, 1.0, len(ids))
        signs = rng.choice([-1.0, 1.0], len(ids))
        for k, mg in zip(ids, mags):
            if mg >= margin[k]:
                raise ParameterError(name, scale, f'a scale whose weights stay below the crease '
                                     f'margin ({margin[k]:.4f} rad at crease {k})')
        return tuple(float(w) for w in mags * signs)

    layout = ReservoirLayout(n_creases=n, input_ids=tuple(inp), feedback_ids=tuple(fb),
                             feedback_group=tuple(grp), sensor_ids=tuple(sens),
                             w_in=weights(inp, w_in, 'w_in'), w_fb=weights(fb, w_fb, 'w_fb'),
                             n_outputs=int(n_outputs), seed=seed)
    layout.validate(rest)
    return layout
