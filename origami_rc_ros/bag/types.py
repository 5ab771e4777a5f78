"""The typestore of the project's bags: ROS 2 Jazzy types plus origami_rc_ros/msg.

The project's .msg files are read from an installed share directory (the venv prefix on the
pip default, a colcon install, any AMENT_PREFIX_PATH entry) or from the source tree."""

from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .errors import BagError

__all__ = ['INTERFACES', 'interface_msg_dir', 'project_typestore']

INTERFACES = 'origami_rc_ros'


def interface_msg_dir() -> Path:
    """Folder holding the package's .msg files (installed share/origami_rc_ros/msg, or msg/ of
    the source tree)."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    candidates = [Path(p) / 'share' / INTERFACES / 'msg' for p in prefixes]
    candidates.append(Path(__file__).resolve().parents[2] / 'msg')   # source tree
    for c in candidates:
        if c.is_dir() and any(c.glob('*.msg')):
            return c
    raise BagError(f'{INTERFACES} message definitions not found (looked in '
                   f'{", ".join(str(c) for c in candidates)}); build the package first')


@lru_cache(maxsize=1)
def project_typestore() -> Typestore:
    """Jazzy's standard types with the project's messages registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for f in sorted(interface_msg_dir().glob('*.msg')):
        types.update(get_types_from_msg(f.read_text(), f'{INTERFACES}/msg/{f.stem}'))
    store.register(types)
    return store
