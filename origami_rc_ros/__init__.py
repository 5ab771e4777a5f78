"""origami_rc_ros: physical reservoir computing with origami over ROS 2."""

# The package's messages and services (origami_rc_ros.msg, origami_rc_ros.srv) are generated
# by rosidl into the install space.  In a colcon install they sit in this very directory; with
# the editable pip install (make setup) they are in .venv's site-packages/origami_rc_ros/,
# which extend_path adds to this package's search path.
from importlib import metadata as _metadata
from pathlib import Path as _Path
from pkgutil import extend_path

__path__ = extend_path(__path__, __name__)


def _version() -> str:
    """package.xml's version: read from the source tree or the share directory beside an
    install, else from pip's metadata (the version lives in package.xml only)."""
    import re
    here = _Path(__file__).resolve().parent
    manifests = [here.parent / 'package.xml']          # the source tree
    if len(here.parents) > 3:                           # <prefix>/lib/pythonX.Y/site-packages/
        manifests.append(here.parents[3] / 'share' / 'origami_rc_ros' / 'package.xml')
    for manifest in manifests:
        if manifest.is_file():
            found = re.search(r'<version>([^<]+)</version>', manifest.read_text())
            if found:
                return found.group(1)
    try:
        return _metadata.version('origami_rc_ros')
    except _metadata.PackageNotFoundError:
        return 'unknown'


__version__ = _version()

# the modules with numba-compiled functions (cache=True)
COMPILED_MODULES = ('physics/kernels.py', 'crawler/dynamics.py', 'nodes/lockstep.py',
                    'reservoir/loop.py', 'reservoir/targets.py')


def numba_cache_dir() -> str:
    """One numba cache directory per version of the compiled modules, named by a digest of
    their sources.  numba's on-disk cache checks only the file of each compiled function, not
    the kernels it inlines from other files: after an edit of physics/kernels.py a cached
    crawler loop kept the old kernel, and the gait trained in process no longer matched the
    one over DDS, whose step was compiled fresh (measured: the weights differed in the last
    bits, with nothing else wrong).  In the package's __pycache__, else (a read-only install)
    under the temporary directory."""
    import hashlib
    import os
    import tempfile
    here = _Path(__file__).resolve().parent
    h = hashlib.sha256()
    for rel in COMPILED_MODULES:
        h.update(rel.encode() + b'\0' + (here / rel).read_bytes())
    name = f'numba-{h.hexdigest()[:16]}'
    for base in (here / '__pycache__', _Path(tempfile.gettempdir()) / 'origami_rc_ros'):
        folder = base / name
        try:
            folder.mkdir(parents=True, exist_ok=True)
            if os.access(folder, os.W_OK):
                return str(folder)
        except OSError:
            pass
    return str(folder)


def _use_numba_cache_dir() -> None:
    """NUMBA_CACHE_DIR as the user set it, else numba_cache_dir() (before numba reads it; if
    numba is already imported, its config directly)."""
    import os
    import sys
    if os.environ.get('NUMBA_CACHE_DIR'):
        return
    folder = numba_cache_dir()
    os.environ['NUMBA_CACHE_DIR'] = folder        # also for the nodes this process starts
    if 'numba' in sys.modules:
        sys.modules['numba'].config.CACHE_DIR = folder


_use_numba_cache_dir()
