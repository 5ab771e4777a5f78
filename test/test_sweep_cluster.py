"""``origami-rc sweep --scheduler`` against a real Dask cluster: a ``dask scheduler`` and two
``dask worker`` processes started from the venv on localhost (random ports), as a lab would
start them; the rows equal the embedded LocalCluster's, also with a worker SIGKILLed in the
middle of the sweep."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).parent / 'dask'
SWEEP = ['sweep', 'stiffness', '--quick', '--size', '5', '--tasks', 'quadratic']

pytestmark = pytest.mark.slow


def _wait(predicate, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')


@pytest.fixture
def dask_cluster(tmp_path):
    """(address, client): a scheduler and two single-threaded workers (each under its nanny,
    which restarts a killed worker process), logs in tmp_path."""
    from distributed import Client
    assert DASK.is_file(), f'{DASK}: dask (distributed) is not installed in this environment'
    info = tmp_path / 'scheduler.json'
    procs = []

    def start(args, log):
        procs.append(subprocess.Popen([str(DASK), *args], stdout=(tmp_path / log).open('w'),
                                      stderr=subprocess.STDOUT, cwd=tmp_path))
    start(['scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
           '--scheduler-file', str(info)], 'scheduler.log')
    try:
        address = _wait(lambda: info.is_file() and info.stat().st_size > 0
                        and json.loads(info.read_text()).get('address'), 60, 'the scheduler')
        for i in range(2):
            start(['worker', address, '--host', '127.0.0.1', '--nworkers', '1', '--nthreads',
                   '1', '--no-dashboard', '--name', f'w{i}'], f'worker{i}.log')
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=120)
            yield address, client
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _origami_rc(args, timeout=600):
    return subprocess.run([sys.executable, '-m', 'origami_rc_ros.cli.main', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _rows(out_dir: Path) -> list[dict]:
    results = json.loads((out_dir / 'stiffness.json').read_text())['results']
    return [{k: v for k, v in r.items() if k != 'wall_s'} for r in results]


def test_sweep_on_a_scheduler_equals_the_embedded_cluster(dask_cluster, tmp_path):
    address, client = dask_cluster
    local = _origami_rc([*SWEEP, '--designs', '2', '--jobs', '2', '--out-dir', tmp_path / 'a'])
    assert local.returncode == 0, local.stderr
    remote = _origami_rc([*SWEEP, '--designs', '2', '--scheduler', address,
                          '--out-dir', tmp_path / 'b'])
    assert remote.returncode == 0, remote.stderr
    assert f'on Dask scheduler {address}' in remote.stderr
    assert 'on Dask LocalCluster of 2 workers' in local.stderr
    assert '2/2 designs' in remote.stderr and 'ETA 0 s, 2 workers' in remote.stderr
    assert _rows(tmp_path / 'b') == _rows(tmp_path / 'a')
    # --jobs belongs to the embedded cluster only
    bad = _origami_rc([*SWEEP, '--scheduler', address, '--jobs', '2', '--out-dir', tmp_path])
    assert bad.returncode == 2 and '--jobs' in bad.stderr and 'dask worker' in bad.stderr


def test_a_worker_killed_mid_sweep_changes_nothing(dask_cluster, tmp_path):
    address, client = dask_cluster
    designs = ['--designs', '4']
    sweep = subprocess.Popen([sys.executable, '-m', 'origami_rc_ros.cli.main', *SWEEP, *designs,
                              '--scheduler', address, '--out-dir', str(tmp_path / 'b')],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             cwd=ROOT)
    try:
        # a worker with a design in flight: kill its process (not the nanny) outright
        busy = _wait(lambda: [w for w, keys in client.processing().items()
                              if any(str(k).startswith('sweep-') for k in keys)], 120,
                     'a worker with a design in flight')[0]
        pids = client.run(os.getpid)
        in_flight = list(client.processing()[busy])
        os.kill(pids[busy], signal.SIGKILL)
        out, err = sweep.communicate(timeout=600)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
    assert sweep.returncode == 0, err
    assert in_flight, 'the killed worker had nothing in flight'
    # the nanny restarted it: a new worker process, and the cluster is whole again
    client.wait_for_workers(2, timeout=60)
    assert pids[busy] not in client.run(os.getpid).values()
    log = (tmp_path / 'b' / 'stiffness.jsonl').read_text().splitlines()
    assert sorted(json.loads(line)['index'] for line in log) == list(range(4))  # no duplicate
    local = _origami_rc([*SWEEP, *designs, '--jobs', '2', '--out-dir', tmp_path / 'a'])
    assert local.returncode == 0, local.stderr
    assert _rows(tmp_path / 'b') == _rows(tmp_path / 'a')


def test_ctrl_c_stops_the_sweep_and_its_workers_and_resume_goes_on(tmp_path):
    import psutil
    out = tmp_path / 'c'
    n = 8                                # enough that the sweep is still running at the SIGINT
    args = [sys.executable, '-m', 'origami_rc_ros.cli.main', *SWEEP, '--designs', str(n),
            '--jobs', '1', '--out-dir', str(out)]
    sweep = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             cwd=ROOT)
    log = out / 'stiffness.jsonl'
    try:
        _wait(lambda: log.is_file() and log.read_text().count('\n') >= 1, 180,
              'the first design')
        children = psutil.Process(sweep.pid).children(recursive=True)
        assert children, 'the LocalCluster has no worker processes'
        sweep.send_signal(signal.SIGINT)
        _, err = sweep.communicate(timeout=60)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
    assert sweep.returncode == 130, err
    assert 'Traceback' not in err
    _, alive = psutil.wait_procs(children, timeout=30)
    assert not alive, f'worker processes left behind: {alive}'
    kept = len([json.loads(line) for line in log.read_text().splitlines()])
    assert 1 <= kept < n
    again = _origami_rc(args[3:] + ['--resume'])
    assert again.returncode == 0, again.stderr
    assert f'{n} designs ({kept} kept)' in again.stderr
    assert [r['index'] for r in _rows(out)] == list(range(n))
