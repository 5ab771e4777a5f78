"""Shared test helpers."""

from __future__ import annotations

import pytest

from origami_rc_ros.cli.main import main


@pytest.fixture
def cli(capsys):
    """Runs `origami-rc ARGS` in process; returns (exit code, stdout, stderr)."""
    def run(args):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:          # argparse refused an option (exit 2)
            code = exc.code
        out = capsys.readouterr()
        return code, out.out, out.err
    return run


# Tests that start ROS nodes or an rclpy context. Under pytest-xdist (`make test` runs
# `-n 2 --dist loadgroup`) they all go to one worker, one after another, so no two DDS runs
# share the 2 cores, while the pure-logic tests run on the other worker.
DDS_MODULES = {'test_nodes', 'test_recording', 'test_crawler_nodes', 'test_interfaces',
               'test_hardware'}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module.__name__.rpartition('.')[2] in DDS_MODULES:
            item.add_marker(pytest.mark.dds)
            item.add_marker(pytest.mark.xdist_group('dds'))
