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
