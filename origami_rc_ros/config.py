"""Design files: geometry, materials, boundary condition, imperfection and simulation settings.

YAML (read by ``yaml_files.load_yaml_file``: safe, size-limited, no aliases or duplicate
keys), every section optional, defaults = the paper's base design (``config/base_design.yaml``
lists them all).  Unknown sections or keys are errors naming the key, so a typo never silently
falls back to a default.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from .physics.errors import ParameterError
from .physics.geometry import Imperfection, MiuraDesign
from .physics.integrate import DEFAULT_STRAIN_LIMIT, DEFAULT_WRAP_MARGIN
from .physics.model import BoundaryCondition, Materials
from .yaml_files import load_yaml_file

__all__ = ['SimulationSettings', 'DesignConfig', 'load_config', 'INTEGRATORS', 'DT_RANGE']

INTEGRATORS = ('verlet', 'rk45')
# the sample (control) period: the paper's 1 ms, down to 10 us (sub-stepping covers stiffer
# designs, so a shorter period only multiplies the steps), up to 10 ms (100 Hz control)
DT_RANGE = (1e-5, 0.01)


@dataclass(frozen=True)
class SimulationSettings:
    dt: float = 1e-3                      # s, fixed step and control period (paper: 1 ms)
    integrator: str = 'verlet'            # 'verlet' (fixed step) or 'rk45' (adaptive reference)
    strain_limit: float = DEFAULT_STRAIN_LIMIT
    wrap_margin: float = DEFAULT_WRAP_MARGIN
    rtol: float = 1e-8                    # rk45 only
    atol: float = 1e-11                   # rk45 only
    # verlet: DKD steps per sample, odd; 'auto': the fewest with (dt/k) omega_max <= 1.5
    substeps: int | str = 'auto'

    def __post_init__(self) -> None:
        for name in ('dt', 'strain_limit', 'rtol', 'atol'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not value == value or value <= 0 or value == float('inf'):
                raise ParameterError(f'simulation.{name}', value, '> 0 (finite)')
        if not DT_RANGE[0] <= self.dt <= DT_RANGE[1]:
            raise ParameterError('simulation.dt', self.dt,
                                 f'[{DT_RANGE[0]:g}, {DT_RANGE[1]:g}] s')
        if self.integrator not in INTEGRATORS:
            raise ParameterError('simulation.integrator', self.integrator, f'one of {INTEGRATORS}')
        if self.substeps != 'auto' and (isinstance(self.substeps, bool)
                                        or not isinstance(self.substeps, int)
                                        or self.substeps < 1 or self.substeps % 2 == 0):
            raise ParameterError('simulation.substeps', self.substeps,
                                 "'auto' or an odd integer >= 1")
        if isinstance(self.wrap_margin, bool) or not isinstance(self.wrap_margin, (int, float)) \
                or not 0 <= self.wrap_margin < 3.14159:
            raise ParameterError('simulation.wrap_margin', self.wrap_margin, '[0, pi) rad')


    def substeps_for(self, model) -> int:
        """Sub-steps per sample for ``model`` (resolves 'auto' by its highest frequency)."""
        if self.substeps != 'auto':
            return int(self.substeps)
        from .physics.analysis import choose_substeps
        return choose_substeps(model, self.dt)[0]


@dataclass(frozen=True)
class DesignConfig:
    geometry: MiuraDesign = field(default_factory=MiuraDesign)
    materials: Materials = field(default_factory=Materials)
    boundary: BoundaryCondition = field(default_factory=BoundaryCondition)
    imperfection: Imperfection | None = None
    simulation: SimulationSettings = field(default_factory=SimulationSettings)

    def to_dict(self) -> dict[str, Any]:
        out = {k: (asdict(v) if v is not None else None) for k, v in self.__dict__.items()}
        out['boundary']['extra_fixed'] = list(out['boundary']['extra_fixed'])
        for key in ('node_mass_range', 'k_crease_range'):     # YAML-safe lists, not tuples
            if out['materials'][key] is not None:
                out['materials'][key] = list(out['materials'][key])
        return out

    def with_overrides(self, **sections: dict[str, Any]) -> DesignConfig:
        """A copy with some keys of some sections replaced (None values are ignored)."""
        data = self.to_dict()
        for name, changes in sections.items():
            changes = {k: v for k, v in changes.items() if v is not None}
            if not changes:
                continue
            if data.get(name) is None:
                data[name] = {}
            data[name].update(changes)
        return DesignConfig.from_dict(data)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> DesignConfig:
        data = {} if data is None else data
        if not isinstance(data, dict):
            raise ParameterError('config', type(data).__name__, 'a mapping of sections')
        types = {'geometry': MiuraDesign, 'materials': Materials, 'boundary': BoundaryCondition,
                 'imperfection': Imperfection, 'simulation': SimulationSettings}
        unknown = sorted(set(data) - set(types))
        if unknown:
            raise ParameterError(f'config.{unknown[0]}', data[unknown[0]],
                                 f'sections {sorted(types)}')
        kwargs: dict[str, Any] = {}
        for name, typ in types.items():
            section = data.get(name)
            if section is None:
                continue
            if not isinstance(section, dict):
                raise ParameterError(name, section, 'a mapping of keys')
            allowed = {f.name for f in fields(typ)}
            bad = sorted(set(section) - allowed)
            if bad:
                raise ParameterError(f'{name}.{bad[0]}', section[bad[0]],
                                     f'keys {sorted(allowed)}')
            if name == 'boundary' and 'extra_fixed' in section:
                ids = section['extra_fixed'] or ()
                if not isinstance(ids, (list, tuple)) or not all(
                        isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in ids):
                    raise ParameterError('boundary.extra_fixed', ids,
                                         'a list of node ids (integers >= 0)')
                section = {**section, 'extra_fixed': tuple(ids)}
            if name == 'imperfection':
                missing = sorted({'chi', 'length'} - set(section))
                if missing:
                    raise ParameterError(f'imperfection.{missing[0]}', None, 'a value in m')
            kwargs[name] = typ(**section)
        return cls(**kwargs)


def load_config(path: str | Path | None) -> DesignConfig:
    """Reads a design YAML file (None: the paper's base design)."""
    if path is None:
        return DesignConfig()
    return DesignConfig.from_dict(load_yaml_file(path, 'config'))
