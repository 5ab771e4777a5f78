"""The process side of a bringup: the nodes' environment (own ROS_DOMAIN_ID, DDS on the
loopback interface only), their command lines, stopping them (SIGINT, SIGTERM, SIGKILL), the
shared memory a killed one leaves, and the tails of their logs."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from ..dds import isolated_env

__all__ = ['node_command', 'ros_env', 'stop', 'log_tails', 'clean_shared_memory']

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
    """The nodes' environment: their own ROS_DOMAIN_ID (unless one is set) and the
    loopback-only DDS profile (origami_rc_ros.dds; with ORIGAMI_RC_DDS=network discovery is
    still kept to localhost unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise)."""
    env = dict(os.environ)
    if domain_id is not None or 'ROS_DOMAIN_ID' not in env:
        env['ROS_DOMAIN_ID'] = str(domain_id if domain_id is not None else 1 + os.getpid() % 200)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env = isolated_env(env)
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
    codes = {name: p.wait() for name, p in procs.items()}
    if any(c < 0 for c in codes.values()):
        clean_shared_memory()            # a node killed by a signal could not remove its own
    return codes


SHM_DIR = Path('/dev/shm')
SHM_PREFIXES = ('fastrtps_', 'fast_datasharing', 'sem.fastrtps_')


def _shm_in_use() -> set[str]:
    """Names of the /dev/shm files some process of ours maps or holds open."""
    used = set()
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for line in (proc / 'maps').read_text().splitlines():
                at = line.find('/dev/shm/')
                if at >= 0:
                    used.add(line[at + 9:].split(' ')[0])
            for fd in (proc / 'fd').iterdir():
                target = os.readlink(fd)
                if target.startswith('/dev/shm/'):
                    used.add(target[9:])
        except OSError:              # gone meanwhile, or not ours
            continue
    return used


def clean_shared_memory(min_age: float = 2.0) -> int:
    """Removes the Fast DDS shared-memory files a killed node left in /dev/shm: first
    ``fastdds shm clean`` (segments and ports whose lock no live process holds), then the
    port files it does not see (no lock file left) that are ours, older than ``min_age`` s
    and mapped or open in no process (the sticky /dev/shm lets nobody remove another user's
    files anyway).  Returns the number of files removed by the second pass."""
    tool = Path(sys.executable).with_name('fastdds')
    cmd = [str(tool)] if tool.exists() else (['fastdds'] if shutil.which('fastdds') else None)
    if cmd is not None:
        try:
            subprocess.run(cmd + ['shm', 'clean'], capture_output=True, timeout=60, check=False)
        except (OSError, subprocess.TimeoutExpired):
            pass
    if not SHM_DIR.is_dir():
        return 0
    used = _shm_in_use()
    now = time.time()
    removed = 0
    for f in SHM_DIR.iterdir():
        try:
            st = f.stat()
        except OSError:
            continue
        if not f.name.startswith(SHM_PREFIXES) or f.name in used or st.st_uid != os.getuid() \
                or now - st.st_mtime < min_age:
            continue
        lock = SHM_DIR / f'{f.name}_el'
        if lock.exists() and _locked(lock):
            continue
        try:
            f.unlink()
            removed += 1
        except OSError:
            pass
    return removed


def _locked(path: Path) -> bool:
    """Whether a live process holds the Fast DDS lock file ``path``."""
    import fcntl
    try:
        with open(path, 'rb') as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                return True
            fcntl.flock(fh, fcntl.LOCK_UN)
            return False
    except OSError:
        return False
