"""Repository layout: the root is the one ament_cmake package origami_rc_ros (messages,
Python package, nodes, launch and config files), as the design card names it.

The colcon build of the clone into a workspace, and what lands where in its install space,
is checked by test_colcon_install.py."""

from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / 'origami_rc_ros'
NODES = ('simulator', 'readout', 'task', 'recorder', 'player', 'gait')


def _manifest() -> ET.Element:
    return ET.parse(ROOT / 'package.xml').getroot()


def test_root_is_the_package():
    for item in ('package.xml', 'CMakeLists.txt', 'setup.py', 'origami_rc_ros', 'config', 'msg',
                 'srv', 'launch', 'test', 'README.md'):
        assert (ROOT / item).exists(), item
    root = _manifest()
    assert root.get('format') == '3'
    assert root.findtext('name') == 'origami_rc_ros'
    assert root.find('export').findtext('build_type') == 'ament_cmake'
    assert 'rosidl_interface_packages' in {e.text for e in root.iter('member_of_group')}
    # no second package below the root (colcon would find two)
    nested = [p for p in ROOT.rglob('package.xml') if p.parent != ROOT
              and not {'.venv', 'build', 'install', 'out', 'log'} & set(p.relative_to(ROOT).parts)]
    assert not nested, nested


def test_every_interface_file_is_generated():
    cmake = (ROOT / 'CMakeLists.txt').read_text()
    files = sorted(str(p.relative_to(ROOT)) for d in ('msg', 'srv') for p in (ROOT / d).iterdir())
    assert files and all(re.fullmatch(r'(msg/\w+\.msg|srv/\w+\.srv)', f) for f in files), files
    listed = re.findall(r'"((?:msg|srv)/\w+\.(?:msg|srv))"', cmake)
    assert sorted(listed) == files


def test_every_python_folder_is_a_package():
    """A folder of modules without __init__.py is a namespace package: importable from the
    source tree, but find_packages() leaves it out of an install (the crawler was missing from
    colcon installs so)."""
    from setuptools import find_packages
    folders = {p.parent for p in PKG.rglob('*.py') if '__pycache__' not in p.parts}
    missing = sorted(str(f.relative_to(ROOT)) for f in folders
                     if not (f / '__init__.py').is_file())
    assert not missing, missing
    found = set(find_packages(str(ROOT), include=['origami_rc_ros', 'origami_rc_ros.*']))
    expected = {'.'.join(f.relative_to(ROOT).parts) for f in folders}
    assert found == expected


def test_node_executables_agree_everywhere():
    """The nodes that CMakeLists.txt installs into lib/origami_rc_ros (where `ros2 run` looks),
    the console scripts of the pip install and the modules are the same six."""
    cmake = (ROOT / 'CMakeLists.txt').read_text()
    assert re.search(r'set\(_nodes ([\w ]+)\)', cmake).group(1).split() == list(NODES)
    assert 'DESTINATION lib/${PROJECT_NAME}' in cmake
    setup = (ROOT / 'setup.py').read_text()
    for exe in NODES:
        assert f"'{exe} = origami_rc_ros.nodes.{exe}:main'" in setup
        tree = ast.parse((PKG / 'nodes' / f'{exe}.py').read_text())
        assert any(isinstance(n, ast.FunctionDef) and n.name == 'main' for n in tree.body), exe
    assert "'origami-rc = origami_rc_ros.cli.main:main'" in setup


# third-party imports of the package -> the package.xml key that provides them
_IMPORT_KEYS = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'numba': 'python3-numba',
    'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib', 'PIL': 'python3-pil',
    'threadpoolctl': 'python3-threadpoolctl', 'mcap': 'python3-mcap-pip',
    'mcap_ros2': 'python3-mcap-ros2-support-pip', 'rosbags': 'python3-rosbags-pip',
    'rclpy': 'rclpy', 'std_msgs': 'std_msgs', 'sensor_msgs': 'sensor_msgs',
    'geometry_msgs': 'geometry_msgs', 'rosgraph_msgs': 'rosgraph_msgs',
    'builtin_interfaces': 'builtin_interfaces', 'rcl_interfaces': 'rcl_interfaces',
    'visualization_msgs': 'visualization_msgs', 'ament_index_python': 'ament_index_python',
    'launch': 'launch', 'launch_ros': 'launch_ros', 'distributed': 'python3-distributed-pip',
    'tqdm': 'python3-tqdm',
}


def test_package_xml_lists_every_runtime_dependency():
    import sys
    imported = set()
    for f in list(PKG.rglob('*.py')) + list((ROOT / 'launch').glob('*.py')):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                imported |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module.split('.')[0])
    third_party = {m for m in imported if m not in sys.stdlib_module_names
                   and m not in ('origami_rc_ros', '__future__')}
    unknown = third_party - set(_IMPORT_KEYS)
    assert not unknown, f'imports without a package.xml key in this test: {sorted(unknown)}'
    deps = {e.text for tag in ('depend', 'exec_depend') for e in _manifest().iter(tag)}
    missing = sorted(_IMPORT_KEYS[m] for m in third_party if _IMPORT_KEYS[m] not in deps)
    assert not missing, missing


def test_version_lives_in_package_xml_only():
    import origami_rc_ros
    assert origami_rc_ros.__version__ == _manifest().findtext('version')
    assert re.search(r"version\s*=\s*['\"]", (ROOT / 'setup.py').read_text()) is None
    assert re.search(r"__version__\s*=\s*['\"]", (PKG / '__init__.py').read_text()) is None


@pytest.mark.parametrize('task', ['quadratic', 'van_der_pol', 'lissajous', 'modulation',
                                  'emulation', 'failure_recovery', 'crawl_training'])
def test_shipped_task_config_is_what_bringup_runs(task):
    """config/<task>.yaml (the launch file's parameters) is the bringup's parameter set:
    regenerate with `origami-rc bringup TASK --write-config config/TASK.yaml`."""
    import yaml
    from origami_rc_ros.bringup import node_parameters
    shipped = yaml.safe_load((ROOT / 'config' / f'{task}.yaml').read_text())
    assert shipped == node_parameters(task)


def test_bringup_with_only_feedback_sensors_runs_the_design_chosen_for_them():
    """`origami-rc bringup failure_recovery --sensor-set feedback` runs what
    `origami-rc task failure_recovery --sensor-set feedback` runs: the N_s = N_a design."""
    from origami_rc_ros.bringup import node_parameters, task_settings
    from origami_rc_ros.reservoir.registry import default_settings
    s = default_settings('van_der_pol', sensors='actuated')
    assert task_settings('van_der_pol', overrides={'sensors': 'actuated'}) == s
    readout = node_parameters('failure_recovery', overrides={'sensors': 'actuated'})
    readout = readout['readout']['ros__parameters']
    assert ((readout['sensors'], readout['w_fb'], readout['layout_seed'])
            == ('actuated', s.w_fb, s.seed))
    assert node_parameters('failure_recovery')['readout']['ros__parameters']['w_fb'] == 0.5


def test_launch_files_build_their_parameters_with_the_bringup_module():
    """The launch files cannot run here (no launch wheels): check statically that they start
    installed executables with launch_parameters(), and that launch_parameters is what
    `origami-rc bringup` and config/<task>.yaml run."""
    from origami_rc_ros.bringup import launch_parameters, node_parameters
    from origami_rc_ros.reservoir.registry import task_names
    for launch_file, nodes in (('task.launch.py', {'simulator', 'readout', 'task'}),
                               ('crawl.launch.py', {'simulator', 'readout', 'task', 'gait'})):
        src = (ROOT / 'launch' / launch_file).read_text()
        tree = ast.parse(src)
        calls = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call)
                 and isinstance(n.func, ast.Name)}
        assert 'launch_parameters' in calls, launch_file
        assert 'crawl_training' in src or launch_file == 'task.launch.py'
        executables = {kw.value.value for n in ast.walk(tree) if isinstance(n, ast.Call)
                       for kw in n.keywords if kw.arg == 'executable'
                       and isinstance(kw.value, ast.Constant)}
        assert executables <= set(NODES), executables
        assert nodes <= set(re.findall(r"'(\w+)'", src)), launch_file
    assert 'task_names' in (ROOT / 'launch' / 'task.launch.py').read_text()   # its choices
    for task in task_names(launch_file='task.launch.py'):
        assert launch_parameters(task) == node_parameters(task), task
        assert (ROOT / 'config' / f'{task}.yaml').is_file(), task
    assert launch_parameters('crawl_training', 'crawl.launch.py') == \
        node_parameters('crawl_training')


@pytest.mark.parametrize('task', ['foo', 'stability', 'crawl'])
def test_launch_refuses_an_unknown_task_with_the_list(task):
    """`ros2 launch origami_rc_ros task.launch.py task:=foo` stops before any node starts
    (before: it warned, started the nodes with defaults and hung)."""
    from origami_rc_ros.bringup import launch_parameters
    from origami_rc_ros.errors import ParameterError
    from origami_rc_ros.reservoir.registry import task_names
    with pytest.raises(ParameterError) as exc:
        launch_parameters(task, 'task.launch.py')
    assert exc.value.field == 'task'
    allowed = task_names(launch_file='task.launch.py')
    assert len(allowed) == 6 and all(t in str(exc.value) for t in allowed), str(exc.value)


def test_every_node_parameter_is_read_only_or_takes_effect():
    """Each declare() in the nodes is read_only or has an on_set hook (declare() refuses
    anything else at start-up, so this also names the offender before any node runs)."""
    offenders = []
    for f in sorted((PKG / 'nodes').glob('*.py')):
        for n in ast.walk(ast.parse(f.read_text())):
            if isinstance(n, ast.Call) and getattr(n.func, 'id', None) == 'declare':
                kw = {k.arg: k.value for k in n.keywords}
                read_only = isinstance(kw.get('read_only'), ast.Constant) and kw['read_only'].value
                if bool(read_only) == ('on_set' in kw):
                    offenders.append(f'{f.name}:{n.lineno}')
    assert not offenders, offenders


def test_declare_refuses_a_parameter_that_is_neither_read_only_nor_live():
    pytest.importorskip('rclpy')
    from origami_rc_ros.nodes.common import declare
    for kwargs in ({}, {'read_only': True, 'on_set': print}):
        with pytest.raises(ValueError, match='exactly one of read_only and on_set'):
            declare(None, 'x', 0.0, 'test', **kwargs)


# raised on purpose with a builtin type: the json encoder's protocol, a check caught at once
# and turned into a ParameterError, the nodes' exit codes, and declare()'s programming error
_BUILTIN_RAISES = {('cli/main.py', 'TypeError'), ('reservoir/readout.py', 'ValueError'),
                   ('nodes/common.py', 'ValueError')}


def test_every_error_is_an_origami_error():
    """One root exception: whatever the package raises for a user's input or a run is an
    OrigamiError (origami_rc_ros.errors), so `except OrigamiError` catches it all."""
    import builtins

    import origami_rc_ros.bag.errors as bag_errors
    import origami_rc_ros.errors as errors
    classes = {n: c for m in (errors, bag_errors) for n, c in vars(m).items()
               if isinstance(c, type) and issubclass(c, Exception)}
    assert all(issubclass(c, errors.OrigamiError) for c in classes.values()), classes
    offenders = []
    for f in sorted(PKG.rglob('*.py')):
        rel = str(f.relative_to(PKG))
        for n in ast.walk(ast.parse(f.read_text())):
            if isinstance(n, ast.Raise) and isinstance(n.exc, ast.Call) \
                    and isinstance(n.exc.func, ast.Name):
                name = n.exc.func.id
                if name == 'SystemExit' or name in classes:
                    continue
                if hasattr(builtins, name) and (rel, name) not in _BUILTIN_RAISES:
                    offenders.append(f'{rel}:{n.lineno} {name}')
    assert not offenders, offenders


def test_the_code_is_clean_under_ruff():
    """ruff.toml: the line length of ament_flake8 (99), pycodestyle and pyflakes."""
    import shutil
    import subprocess
    import sys
    ruff = Path(sys.prefix) / 'bin' / 'ruff'
    assert ruff.is_file() or shutil.which('ruff'), 'ruff missing: run make setup'
    proc = subprocess.run([str(ruff) if ruff.is_file() else 'ruff', 'check', '--no-cache', '.'],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-1000:]
    assert '\nline-length = 99\n' in (ROOT / 'ruff.toml').read_text()


def test_numba_cache_is_keyed_by_every_compiled_module(tmp_path):
    """numba's cache checks only each function's own file, not the kernels it inlines from
    other files (a stale crawler loop once broke the DDS bit-identity): the package points
    numba at one cache folder per version of all compiled modules."""
    import os
    import shutil
    import subprocess
    import sys

    import numba

    import origami_rc_ros
    compiled = sorted(str(p.relative_to(PKG)) for p in PKG.rglob('*.py')
                      if '@njit' in p.read_text())
    assert compiled == sorted(origami_rc_ros.COMPILED_MODULES)
    folder = origami_rc_ros.numba_cache_dir()
    # set by the package unless the user set it
    assert numba.config.CACHE_DIR == os.environ['NUMBA_CACHE_DIR']
    code = 'import origami_rc_ros; print(origami_rc_ros.numba_cache_dir())'
    env = {k: v for k, v in os.environ.items() if k != 'NUMBA_CACHE_DIR'}
    names = []
    for edit in ('', '\n# an edit of a kernel file\n'):
        copy = tmp_path / ('edited' if edit else 'same') / 'origami_rc_ros'
        shutil.copytree(PKG, copy, ignore=shutil.ignore_patterns('__pycache__'))
        with open(copy / 'physics' / 'kernels.py', 'a') as f:
            f.write(edit)
        out = subprocess.run([sys.executable, '-c', code], cwd=copy.parent, env=env,
                             check=True, capture_output=True, text=True).stdout.strip()
        assert out.startswith(str(copy)), out                 # the copy's own __pycache__
        names.append(Path(out).name)
    assert names[0] == Path(folder).name                       # same sources, same folder
    assert names[1] != names[0]                                # an edited kernel: a new one


def test_dt_has_one_source():
    """Every node declares dt through common.declare_dt (one name, range and meaning), and a
    bringup gives every node the same value (before, the readout ignored it: a design with
    another dt would have put the readout's steps out of step with the simulator's)."""
    from origami_rc_ros.bringup import node_parameters
    from origami_rc_ros.reservoir.registry import TASKS, task_names
    for f in sorted((PKG / 'nodes').glob('*.py')):
        for n in ast.walk(ast.parse(f.read_text())):
            if isinstance(n, ast.Call) and getattr(n.func, 'id', None) == 'declare' \
                    and len(n.args) > 1 and isinstance(n.args[1], ast.Constant):
                assert n.args[1].value != 'dt' or f.name == 'common.py', f'{f.name}:{n.lineno}'
    for f in ('simulator', 'readout', 'task', 'gait'):
        assert 'declare_dt(self' in (PKG / 'nodes' / f'{f}.py').read_text(), f
    for task in task_names(bringup=True):
        if not TASKS[task].trained:
            continue                           # need a weights file; the same code path
        params = node_parameters(task)
        dts = {name: p['ros__parameters'].get('dt') for name, p in params.items()}
        assert len(set(dts.values())) == 1 and None not in dts.values(), (task, dts)
