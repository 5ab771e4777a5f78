"""The process side of a bringup: the nodes' environment (own ROS_DOMAIN_ID, discovery on
localhost only), their command lines, stopping them (SIGINT, SIGTERM, SIGKILL) and the tails
of their logs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

__all__ = ['node_command', 'ros_env', 'stop', 'log_tails']

def log_tails(out_dir: Path, names, lines: int = 3) -> str:
    """The last lines of the named nodes' logs, for an error message that shows the cause."""
    parts = []
    for name in names:
        path = out_dir / f'{name}.log'
        tail = [ln[:300] for ln in (path.read_text(errors='replace').splitlines()
                                    if path.is_file() else []) if ln.strip()][-lines:]
        if tail:
            parts.append(f'\n  {name}.log: ' + '\n    '.join(tail))
    return ''.join(parts)


def node_command(node: str, params: Path) -> list[str]:
    return [sys.executable, '-m', f'origami_rc_ros.nodes.{node}', '--ros-args',
            '--params-file', str(params)]


def ros_env(domain_id: int | None = None) -> dict[str, str]:
    env = dict(os.environ)
    if domain_id is not None or 'ROS_DOMAIN_ID' not in env:
        env['ROS_DOMAIN_ID'] = str(domain_id if domain_id is not None else 1 + os.getpid() % 200)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('PYTHONUNBUFFERED', '1')
    return env


def stop(procs: dict[str, subprocess.Popen], grace: float = 10.0,
         natural: float = 0.0) -> dict[str, int]:
    """Waits ``natural`` s for the children to end by themselves, then SIGINT, SIGTERM,
    SIGKILL; returns every child's exit code."""
    deadline = time.monotonic() + natural
    for p in procs.values():
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        alive = [p for p in procs.values() if p.poll() is None]
        if not alive:
            break
        for p in alive:
            p.send_signal(sig)
        deadline = time.monotonic() + wait
        for p in alive:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    return {name: p.wait() for name, p in procs.items()}
