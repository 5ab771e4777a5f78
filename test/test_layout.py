"""Repository layout: two ROS 2 packages side by side, so `colcon build` in a workspace finds both.

colcon stops descending at the first folder it identifies as a package (package.xml for ROS
packages, setup.py for plain Python ones), so the repository root must be neither.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _manifest(folder: str) -> ET.Element:
    return ET.parse(ROOT / folder / 'package.xml').getroot()


def test_root_is_not_a_package():
    for marker in ('package.xml', 'setup.py', 'setup.cfg', 'CMakeLists.txt', 'COLCON_IGNORE'):
        assert not (ROOT / marker).exists(), f'{marker} at the repository root hides the packages from colcon'


@pytest.mark.parametrize('folder, build_type', [('origami_rc_ros', 'ament_python'),
                                                ('origami_rc_interfaces', 'ament_cmake')])
def test_packages_side_by_side(folder, build_type):
    root = _manifest(folder)
    assert root.get('format') == '3'
    assert root.findtext('name') == folder
    assert root.find('export').findtext('build_type') == build_type


def test_node_package_depends_on_its_messages():
    deps = {e.text for e in _manifest('origami_rc_ros').iter('exec_depend')}
    assert 'origami_rc_interfaces' in deps
    iface = _manifest('origami_rc_interfaces')
    assert 'rosidl_interface_packages' in {e.text for e in iface.iter('member_of_group')}


def test_ament_python_files_installed_where_ros2_run_looks():
    cfg = (ROOT / 'origami_rc_ros' / 'setup.cfg').read_text()
    assert 'install_scripts=$base/lib/origami_rc_ros' in cfg
    assert (ROOT / 'origami_rc_ros' / 'resource' / 'origami_rc_ros').is_file()
    assert (ROOT / 'origami_rc_ros' / 'origami_rc_ros' / '__init__.py').is_file()


@pytest.mark.parametrize('task', ['quadratic', 'van_der_pol', 'lissajous', 'modulation',
                                  'emulation', 'failure_recovery', 'crawl_training'])
def test_shipped_task_config_is_what_bringup_runs(task):
    """config/<task>.yaml (the launch file's parameters) is the bringup's parameter set:
    regenerate with `origami-rc bringup TASK --write-config origami_rc_ros/config/TASK.yaml`."""
    import yaml
    from origami_rc_ros.nodes.bringup import node_parameters
    shipped = yaml.safe_load((ROOT / 'origami_rc_ros' / 'config' / f'{task}.yaml').read_text())
    assert shipped == node_parameters(task)


def test_bringup_with_only_feedback_sensors_runs_the_design_chosen_for_them():
    """`origami-rc bringup failure_recovery --sensor-set feedback` runs what
    `origami-rc task failure_recovery --sensor-set feedback` runs: the N_s = N_a design."""
    from origami_rc_ros.nodes.bringup import node_parameters, task_settings
    from origami_rc_ros.reservoir.tasks import default_settings
    s = default_settings('van_der_pol', sensors='actuated')
    assert task_settings('van_der_pol', overrides={'sensors': 'actuated'}) == s
    readout = node_parameters('failure_recovery', overrides={'sensors': 'actuated'})
    readout = readout['readout']['ros__parameters']
    assert (readout['sensors'], readout['w_fb'], readout['layout_seed']) == ('actuated', s.w_fb, s.seed)
    assert node_parameters('failure_recovery')['readout']['ros__parameters']['w_fb'] == 0.5


def test_launch_file_names_installed_executables_and_configs():
    """The launch file cannot run here (no launch wheels); check what it refers to statically."""
    import ast
    src = (ROOT / 'origami_rc_ros' / 'launch' / 'task.launch.py').read_text()
    tree = ast.parse(src)
    executables = {kw.value.value for n in ast.walk(tree) if isinstance(n, ast.Call)
                   for kw in n.keywords if kw.arg == 'executable'}
    setup = (ROOT / 'origami_rc_ros' / 'setup.py').read_text()
    assert executables == {'simulator', 'readout', 'task'}
    for exe in executables:
        assert f"'{exe} = origami_rc_ros.nodes.{exe}:main'" in setup
    choices = [kw.value.value for n in ast.walk(tree) if isinstance(n, ast.Call)
               for kw in n.keywords if kw.arg == 'description'][0]
    for task in (c.strip() for c in choices.split('|')):
        assert (ROOT / 'origami_rc_ros' / 'config' / f'{task}.yaml').is_file(), task


def test_crawl_launch_file_names_installed_executables_and_config():
    src = (ROOT / 'origami_rc_ros' / 'launch' / 'crawl.launch.py').read_text()
    assert "for exe in ('simulator', 'readout', 'task', 'gait')" in src
    assert "'crawl_training.yaml'" in src
    setup = (ROOT / 'origami_rc_ros' / 'setup.py').read_text()
    for exe in ('simulator', 'readout', 'task', 'gait'):
        assert f"'{exe} = origami_rc_ros.nodes.{exe}:main'" in setup
    assert (ROOT / 'origami_rc_ros' / 'config' / 'crawl_training.yaml').is_file()
