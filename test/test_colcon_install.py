"""`colcon build` of the clone in a workspace's src/, as a ROS 2 user does it: a plain
(non-symlinked) install, then what lands where in the install space.

A symlinked or editable install hides missing files (a folder without __init__.py, a launch
file not installed), so this one copies: the nodes in lib/origami_rc_ros/ where `ros2 run`
looks, launch and config files in share/origami_rc_ros/, the Python package with the generated
msg/ and srv/ in site-packages, every source module there, and a node started from the
install space alone (the source tree out of reach) stops on a bad parameter with the message.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
COLCON = VENV / 'bin' / 'colcon'
NODES = ('simulator', 'readout', 'task', 'recorder', 'player', 'gait')

pytestmark = pytest.mark.slow


def _tracked_files() -> list[str]:
    out = subprocess.run(['git', 'ls-files', '-co', '--exclude-standard'], cwd=ROOT,
                         check=True, capture_output=True, text=True).stdout
    return [f for f in out.splitlines() if (ROOT / f).is_file()]


@pytest.fixture(scope='module')
def install(tmp_path_factory) -> Path:
    """Builds a copy of the clone with colcon in an empty workspace; returns install/."""
    assert COLCON.is_file(), f'{COLCON} missing: run make setup'
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'origami_rc_ros'
    for f in _tracked_files():                      # the clone's files, no build products
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), CMAKE_PREFIX_PATH=str(VENV),
               PATH=f'{VENV / "bin"}{os.pathsep}{os.environ.get("PATH", "")}')
    proc = subprocess.run([str(COLCON), 'build', '--base-paths', 'src', '--cmake-args',
                           f'-DPython3_EXECUTABLE={sys.executable}',
                           '-DBUILD_TESTING=OFF'],
                          cwd=ws, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    assert (ws / 'install' / 'origami_rc_ros').is_dir(), proc.stdout[-2000:]
    return ws / 'install'


def _site_packages(prefix: Path) -> Path:
    # lib/python3.X/site-packages
    rel = Path(sysconfig.get_path('purelib')).relative_to(sys.prefix)
    return prefix / rel


def test_colcon_finds_one_package(tmp_path):
    env = dict(os.environ, PATH=f'{VENV / "bin"}{os.pathsep}{os.environ.get("PATH", "")}')
    src = tmp_path / 'src'
    src.mkdir()
    (src / 'origami_rc_ros').symlink_to(ROOT)
    out = subprocess.run([str(COLCON), 'list', '--base-paths', 'src'], cwd=tmp_path, env=env,
                         check=True, capture_output=True, text=True).stdout
    assert out.split() == ['origami_rc_ros', 'src/origami_rc_ros', '(ros.ament_cmake)'], out


def test_install_space_layout(install):
    prefix = install / 'origami_rc_ros'
    for exe in NODES:
        path = prefix / 'lib' / 'origami_rc_ros' / exe
        assert path.is_file() and os.access(path, os.X_OK), path
    cli = prefix / 'bin' / 'origami-rc'
    assert cli.is_file() and os.access(cli, os.X_OK), cli
    share = prefix / 'share' / 'origami_rc_ros'
    assert {p.name for p in (share / 'launch').iterdir()} == \
        {p.name for p in (ROOT / 'launch').glob('*.launch.py')}
    assert {p.name for p in (share / 'config').iterdir()} == \
        {p.name for p in (ROOT / 'config').glob('*.yaml')}
    assert (share / 'package.xml').is_file()
    for d in ('msg', 'srv'):
        assert ({p.name for p in (share / d).glob(f'*.{d}')}
                == {p.name for p in (ROOT / d).iterdir()})
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'origami_rc_ros').is_file()
    # every module of the source package is installed (a missing __init__.py drops a folder)
    site = _site_packages(prefix) / 'origami_rc_ros'
    source = {p.relative_to(ROOT / 'origami_rc_ros')
              for p in (ROOT / 'origami_rc_ros').rglob('*.py') if '__pycache__' not in p.parts}
    installed = {p.relative_to(site) for p in site.rglob('*.py') if '__pycache__' not in p.parts}
    assert source <= installed, sorted(map(str, source - installed))
    assert (site / 'msg' / '__init__.py').is_file() and (site / 'srv' / '__init__.py').is_file()
    assert ((site / '__init__.py').read_text()
            == (ROOT / 'origami_rc_ros' / '__init__.py').read_text())


def _install_env(install: Path) -> dict:
    prefix = install / 'origami_rc_ros'
    return {'HOME': os.environ.get('HOME', '/tmp'),
            'PATH': os.environ.get('PATH', '/usr/bin:/bin'),
            'PYTHONPATH': str(_site_packages(prefix)),
            'AMENT_PREFIX_PATH': f'{prefix}{os.pathsep}{VENV}',
            'LD_LIBRARY_PATH': f'{prefix / "lib"}{os.pathsep}{VENV / "lib"}',
            'ROS_DOMAIN_ID': '231', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}


def test_package_imports_from_the_install_space(install):
    """From / (the source tree not on the path): the package, the crawler, the messages and the
    launch/config files through the ament index all come from the install space."""
    code = '''
import origami_rc_ros, origami_rc_ros.crawler, origami_rc_ros.nodes.gait, origami_rc_ros.msg
from origami_rc_ros.msg import ReadoutOutput
from origami_rc_ros.srv import SolveReadout
from rclpy.serialization import deserialize_message, serialize_message
from ament_index_python.packages import get_package_share_directory
m = ReadoutOutput(step=3, output=[0.25])
assert deserialize_message(serialize_message(m), ReadoutOutput) == m
for mod in (origami_rc_ros, origami_rc_ros.crawler, origami_rc_ros.nodes.gait, origami_rc_ros.msg):
    print(mod.__file__)
print(get_package_share_directory('origami_rc_ros'))
print(origami_rc_ros.__version__)
'''
    proc = subprocess.run([sys.executable, '-c', code], cwd='/', env=_install_env(install),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.split()
    prefix = str(install / 'origami_rc_ros')
    assert all(line.startswith(prefix) for line in lines[:-1]), lines
    import xml.etree.ElementTree as ET
    assert lines[-1] == ET.parse(ROOT / 'package.xml').getroot().findtext('version')


def test_installed_node_starts_and_refuses_a_bad_parameter(install):
    """`ros2 run origami_rc_ros simulator --ros-args -p dt:=0.5` runs this file: it must start
    from the install space and stop at start-up with the parameter's name and range."""
    exe = install / 'origami_rc_ros' / 'lib' / 'origami_rc_ros' / 'simulator'
    proc = subprocess.run([str(exe), '--ros-args', '-p', 'dt:=0.5'], cwd='/',
                          env=_install_env(install), capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out[-3000:]
    assert 'dt' in out and 'invalid parameter' in out, out[-3000:]
