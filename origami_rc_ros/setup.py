from glob import glob

from setuptools import find_packages, setup

package_name = 'origami_rc_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    package_data={package_name: ['data/*.yaml']},
    install_requires=['setuptools'],
    zip_safe=True,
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
