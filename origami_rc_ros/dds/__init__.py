"""Isolation of the nodes' DDS traffic (no ROS import: usable before rclpy starts).

By default every node of the package, bringup, the launch files and the tests talk over the
loopback interface only: the Fast DDS profile ``loopback.xml`` (UDP on 127.0.0.1, unicast
discovery to 127.0.0.1, shared memory between processes of this host, no socket on another
interface), applied by :func:`apply_isolation` before ``rclpy.init``.  ROS 2's
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` limits discovery only: the sockets still bind
every interface, and a publisher in another network namespace that could reach the host
found and commanded the simulator (issue 13).

Open it up for a real robot with ``ORIGAMI_RC_DDS=network`` (then ROS 2's own settings, e.g.
``ROS_AUTOMATIC_DISCOVERY_RANGE``, ``ROS_STATIC_PEERS``, apply), or give your own Fast DDS
profiles file (``FASTRTPS_DEFAULT_PROFILES_FILE``): either leaves the environment alone, as
does another RMW implementation.  docs/NODES.md, "Isolation".
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

__all__ = ['LOOPBACK_PROFILE', 'PROFILE_VARIABLES', 'isolated_env', 'apply_isolation',
           'isolation_mode']

LOOPBACK_PROFILE = Path(__file__).resolve().with_name('loopback.xml')
# Fast DDS 2.x reads the first, 3.x the second
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def isolation_mode(env: Mapping[str, str]) -> str:
    """'loopback' (the profile applies), 'network' (opted out), 'own profile' or 'other rmw'."""
    if env.get('ORIGAMI_RC_DDS', 'loopback') == 'network':
        return 'network'
    if not env.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp').startswith('rmw_fastrtps'):
        return 'other rmw'
    own = [env[v] for v in PROFILE_VARIABLES if env.get(v)]
    if own and any(Path(p).resolve() != LOOPBACK_PROFILE for p in own):
        return 'own profile'
    return 'loopback'


def isolated_env(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` with the loopback-only profile set, where :func:`isolation_mode` says so.
    The discovery range becomes SYSTEM_DEFAULT: with LOCALHOST or SUBNET the RMW replaces the
    profile's transports with its own (rmw_fastrtps_shared_cpp, participant.cpp)."""
    out = dict(env)
    if isolation_mode(env) != 'loopback':
        return out
    for var in PROFILE_VARIABLES:
        out[var] = str(LOOPBACK_PROFILE)
    out['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
    out.pop('ROS_STATIC_PEERS', None)        # peers beyond loopback are what is kept out
    return out


def apply_isolation() -> str:
    """Sets this process's environment (before rclpy.init); returns the mode."""
    mode = isolation_mode(os.environ)
    os.environ.update(isolated_env(os.environ))
    if mode == 'loopback':
        os.environ.pop('ROS_STATIC_PEERS', None)
    return mode
