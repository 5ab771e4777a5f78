"""The pip path (make setup): origami_rc_ros as an editable Python package with its console
scripts.  The messages come from the rosidl build of CMakeLists.txt (tools/build_interfaces.sh);
in a ROS 2 workspace, colcon builds the package with CMakeLists.txt alone (ament_cmake)."""

import re
from pathlib import Path

from setuptools import find_packages, setup

# the version lives in package.xml only
_manifest = (Path(__file__).resolve().parent / 'package.xml').read_text()
_version = re.search(r'<version>([^<]+)</version>', _manifest).group(1)

setup(
    name='origami_rc_ros',
    version=_version,
    packages=find_packages(include=['origami_rc_ros', 'origami_rc_ros.*']),
    package_data={'origami_rc_ros.dds': ['*.xml']},
    zip_safe=False,
    maintainer='origami_rc_ros developers',
    maintainer_email='origami-rc-ros@example.com',
    description='Physical reservoir computing with a simulated Miura-ori sheet over ROS 2.',
    license='BSD-3-Clause',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'origami-rc = origami_rc_ros.cli.main:main',
            'simulator = origami_rc_ros.nodes.simulator:main',
            'readout = origami_rc_ros.nodes.readout:main',
            'task = origami_rc_ros.nodes.task:main',
            'recorder = origami_rc_ros.nodes.recorder:main',
            'player = origami_rc_ros.nodes.player:main',
            'gait = origami_rc_ros.nodes.gait:main',
        ],
    },
)
