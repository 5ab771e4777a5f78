"""Input signals in simulated time (seconds); pure numpy, vectorised over t."""

from __future__ import annotations

import numpy as np

__all__ = ['emulation_input', 'sine', 'SIGNALS']

# Paper Table 2: u(t) = 0.2 sin(2 pi f1 t) sin(2 pi f2 t) sin(2 pi f3 t)
EMULATION_FREQUENCIES_HZ = (2.11, 3.73, 4.33)


def emulation_input(t: np.ndarray | float) -> np.ndarray:
    """The emulation-task input u(t) of Table 2."""
    t = np.asarray(t, dtype=float)
    f1, f2, f3 = EMULATION_FREQUENCIES_HZ
    return (0.2 * np.sin(2 * np.pi * f1 * t) * np.sin(2 * np.pi * f2 * t)
            * np.sin(2 * np.pi * f3 * t))


def sine(t: np.ndarray | float, amplitude: float = 1.0, frequency_hz: float = 1.0) -> np.ndarray:
    return amplitude * np.sin(2 * np.pi * frequency_hz * np.asarray(t, dtype=float))


SIGNALS = ('none', 'emulation', 'sine')
