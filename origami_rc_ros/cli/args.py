"""Checked command-line values: every number the CLI takes is parsed by one of these, so a bad
one stops argparse at once (exit 2, one line naming the option and the allowed range) before
anything is computed; and the checks that need more than one value (the memory a run would
take, a path that must be writable)."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
from typing import Callable

from ..errors import ParameterError

__all__ = ['Parser', 'real', 'integer', 'SEED', 'DURATION', 'check_writable', 'check_run_memory',
           'memory_bytes', 'progress_options', 'progress_reporter']


def _interval(lo, hi, open_lo: bool, open_hi: bool, unit: str) -> str:
    def num(v) -> str:
        return str(v) if isinstance(v, int) else f'{v:g}'
    left = '(' if open_lo else '['
    right = ')' if open_hi else ']'
    text = f'{left}{num(lo)}, {num(hi)}{right}' if lo is not None and hi is not None else (
        f'{">" if open_lo else ">="} {num(lo)}' if lo is not None else
        f'{"<" if open_hi else "<="} {num(hi)}' if hi is not None else 'a finite number')
    return text + (f' {unit}' if unit else '')


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error (the usage is one --help away): exit 2."""

    def error(self, message: str):
        self.exit(2, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


def real(lo: float | None = None, hi: float | None = None, *, open_lo: bool = False,
         open_hi: bool = False, unit: str = '') -> Callable[[str], float]:
    """An argparse type: a finite float in the interval (ends closed unless open_*)."""
    allowed = _interval(lo, hi, open_lo, open_hi, unit)

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a number: allowed {allowed}') \
                from None
        ok = math.isfinite(value) and not (
            lo is not None and (value < lo or (open_lo and value == lo))) and not (
            hi is not None and (value > hi or (open_hi and value == hi)))
        if not ok:
            raise argparse.ArgumentTypeError(f'{text} is invalid: allowed {allowed}')
        return value
    parse.__name__ = 'number'
    return parse


def integer(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [lo, hi]."""
    allowed = _interval(lo, hi, False, False, '')

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer: allowed {allowed}') \
                from None
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f'{text} is invalid: allowed {allowed}')
        return value
    parse.__name__ = 'integer'
    return parse


SEED = integer(0, 2**32 - 1)            # numpy's SeedSequence takes any integer >= 0
DURATION = real(0.0, 1e6, open_lo=True, unit='s')


def check_writable(path: str | Path | None, field: str, directory: bool = False) -> None:
    """That ``path`` (a file to write, or a directory to create files in) can be written:
    checked before a run, so that a result is never lost at the end of the computation."""
    if not path:
        return
    p = Path(path)
    target = p if directory else p.parent
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(field, str(path), f'a writable path ({exc.strerror})') from None
    probe = target / f'.origami-rc-write-test-{os.getpid()}'
    try:
        probe.write_bytes(b'')
        probe.unlink()
    except OSError as exc:
        raise ParameterError(field, str(path), f'a writable path ({exc.strerror})') from None
    if not directory and p.is_dir():
        raise ParameterError(field, str(path), 'a file path (it is a directory)')


def memory_bytes() -> int:
    """Physical memory of the machine [bytes]."""
    try:
        return os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES')
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def check_run_memory(field: str, seconds: float, dt: float, values_per_step: int,
                     fraction: float = 0.5) -> None:
    """A run of ``seconds`` at ``dt`` that keeps ``values_per_step`` floats per step must fit
    in ``fraction`` of the machine's memory: else ParameterError naming ``field`` and the
    longest run that fits (at filing, --duration 1e9 died in a MemoryError traceback)."""
    per_second = values_per_step * 8 / dt
    limit = fraction * memory_bytes()
    if seconds * per_second > limit:
        raise ParameterError(field, seconds, f'<= {limit / per_second:.4g} s for this design: '
                             f'{values_per_step} values per {dt:g} s step, at most '
                             f'{fraction:.0%} of the {memory_bytes() / 2**30:.1f} GiB of memory')


def progress_options(p: argparse.ArgumentParser) -> None:
    """--progress-every and --no-progress: the progress lines of an in-process run (stderr)."""
    g = p.add_argument_group('progress (on stderr: a tqdm bar on a terminal, else plain lines)')
    g.add_argument('--progress-every', type=real(0.0, 3600.0, open_lo=True, unit='s'),
                   default=5.0, metavar='S',
                   help='a progress line at least every S s of wall time (default 5)')
    g.add_argument('--no-progress', dest='progress', action='store_false',
                   help='no progress lines')


def progress_reporter(args: argparse.Namespace):
    """The command's progress.ProgressReporter on stderr, with its heartbeat (None with
    --no-progress); the command closes it."""
    if not getattr(args, 'progress', True):
        return None
    from ..progress import ProgressReporter
    label = ' '.join(['origami-rc'] + [str(v) for v in (getattr(args, 'command', None),
                                                         getattr(args, 'name', None)) if v])
    return ProgressReporter(every=getattr(args, 'progress_every', 5.0), heartbeat=True,
                            label=label)
