"""The processes of a run: each node and helper started as a child of its own, logged, and
stopped in order.

Children start in their own session (a terminal's Ctrl-C reaches only the bring-up, which stops
them in order: SIGINT, then SIGTERM, then SIGKILL, the recorder last so it sees every message)
and with a parent-death signal, so none outlives a killed bring-up. A run directory holds
``params/`` (the parameter files), ``logs/`` (each process's output), ``stats/`` (what each
node wrote on exit) and ``pids.json``.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
import time

import yaml

__all__ = ['Bringup', 'NODES', 'OPTIONAL_NODES', 'PROCESSES', 'STOP_ORDER', 'wait_for_port',
           'wait_for_file']

# node name -> python module
NODES = {
    'tvc_recorder': 'tvc_bringup.recorder',
    'tvc_plant': 'tvc_plant_node.plant_node',
    'tvc_controller': 'tvc_controller_node.controller_node',
    'tvc_autopilot': 'tvc_autopilot_node.autopilot_node',
    'tvc_canopen_driver': 'tvc_canopen_driver.driver_node',
}
# started only when asked for (tvc hil --foxglove), and not watched for an early exit
OPTIONAL_NODES = {'tvc_view': 'tvc_bringup.view'}
# processes that are not ROS nodes (--drive canopen): name -> python module
PROCESSES = {
    'tvc_can_bus': 'tvc_canopen_driver.bus',
    'tvc_sim_drive': 'tvc_canopen_driver.sim_drive',
}
STOP_ORDER = ('tvc_view', 'tvc_autopilot', 'tvc_controller', 'tvc_plant', 'tvc_canopen_driver',
              'tvc_sim_drive', 'tvc_can_bus', 'tvc_recorder')


def _parent_death_signal() -> None:     # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except OSError:
        pass


class Bringup:
    """The processes of one HIL run."""

    def __init__(self, run_dir: str, env: dict | None = None,
                 ros_args: list[str] | None = None) -> None:
        self.run_dir = run_dir
        self.ros_args = list(ros_args or [])
        from tvc_ros.runner import ros_environment
        self.env = ros_environment(dict(os.environ if env is None else env))
        self.env['PYTHONUNBUFFERED'] = '1'
        self.procs: dict[str, subprocess.Popen] = {}
        self.pids: dict[str, list[int]] = {}
        self.logs = {}
        for sub in ('params', 'logs', 'stats'):
            os.makedirs(os.path.join(run_dir, sub), exist_ok=True)

    def path(self, *parts: str) -> str:
        return os.path.join(self.run_dir, *parts)

    def start(self, node: str, params: dict, env: dict | None = None) -> subprocess.Popen:
        """Start ROS node ``node`` with the parameter file of ``params``."""
        module = {**NODES, **OPTIONAL_NODES}[node]
        pfile = self.path('params', f'{node}.yaml')
        with open(pfile, 'w', encoding='utf-8') as f:
            yaml.safe_dump(params, f, sort_keys=False)
        return self.start_process(node, ['-m', module, '--ros-args', '--params-file', pfile,
                                         *self.ros_args], env)

    def start_process(self, node: str, argv: list[str], env: dict | None = None
                      ) -> subprocess.Popen:
        """Start ``python argv`` as the process ``node`` of the run."""
        name = f'{node}.log'
        n = 1
        while os.path.exists(self.path('logs', name)):      # a restarted node: a new log
            n += 1
            name = f'{node}.{n}.log'
        log = open(self.path('logs', name), 'w', encoding='utf-8')
        self.logs[node] = log
        proc = subprocess.Popen([sys.executable, *argv], stdout=log, stderr=subprocess.STDOUT,
                                env={**self.env, **(env or {})},
                                start_new_session=True, preexec_fn=_parent_death_signal)
        self.procs[node] = proc
        self.pids.setdefault(node, []).append(proc.pid)
        tmp = self.path('pids.json.tmp')
        with open(tmp, 'w', encoding='utf-8') as f:
            json.dump(self.pids, f)
        os.replace(tmp, self.path('pids.json'))     # readers never see a half-written file
        return proc

    def kill(self, node: str) -> None:
        """SIGKILL, as a crash would: no clean-up in the node."""
        p = self.procs.get(node)
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()

    def freeze(self, node: str, seconds: float) -> None:
        """SIGSTOP now and SIGCONT ``seconds`` later, as a process that stalls would."""
        p = self.procs.get(node)
        if p is None or p.poll() is not None:
            return
        p.send_signal(signal.SIGSTOP)
        threading.Timer(seconds, lambda: p.poll() is None and p.send_signal(signal.SIGCONT)
                        ).start()

    def alive(self, node: str) -> bool:
        p = self.procs.get(node)
        return p is not None and p.poll() is None

    def stop(self, node: str, grace_s: float = 5.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL; the exit status (negative: the signal)."""
        p = self.procs.get(node)
        if p is None:
            return None
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 3.0),
                          (signal.SIGKILL, 3.0)):
            if p.poll() is not None:
                break
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                p.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        code = p.poll()
        log = self.logs.pop(node, None)
        if log is not None:
            log.close()
        return code

    def stop_all(self) -> dict:
        return {n: self.stop(n) for n in STOP_ORDER if n in self.procs}

    def started(self) -> list[str]:
        """The processes of the run, in start order."""
        return list(self.procs)

    def last_words(self, node: str) -> str:
        """The last line a node logged, for a one-line error."""
        tail = self.log_tail(node, 1)
        return tail or 'no output'

    def log_tail(self, node: str, lines: int = 5) -> str:
        try:
            with open(self.path('logs', f'{node}.log'), encoding='utf-8') as f:
                return ''.join(f.readlines()[-lines:]).strip()
        except OSError:
            return ''


def wait_for_port(host: str, port: int, timeout_s: float, procs: list[subprocess.Popen]
                  ) -> bool:
    """Wait until a server accepts connections on ``host``:``port``."""
    import socket
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            if any(p.poll() is not None for p in procs):
                return False
            time.sleep(0.05)
    return False


def wait_for_file(path: str, timeout_s: float, procs: list[subprocess.Popen]) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if os.path.exists(path):
            return True
        if any(p.poll() is not None for p in procs):
            return False
        time.sleep(0.05)
    return False
