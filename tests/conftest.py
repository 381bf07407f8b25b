"""Test-suite defaults: DDS stays on loopback, each run holds a ROS domain of its own, and
hypothesis draws the same examples on every CI run.

Domains: a run takes the first free id of 1..100 (starting at a place that depends on its pid)
by holding an exclusive lock on ``/tmp/tvc-ros-domain-<id>.lock`` until it exits, so two runs on
this machine never share a domain (``pid % 100`` collided about once in a hundred). A
``ROS_DOMAIN_ID`` set in the environment is used as it is (and locked, so that allocating runs
avoid it); :func:`allocate_domain` gives a test a further domain of its own.

``colcon_workspace``: one ``colcon build`` of ros2_ws/ for every test that needs the install.

Waiting: :func:`wait_until` is how a test waits for an event of another thread or process (a
message, a log line, a state) -- polled up to a generous deadline, never a fixed sleep after which
the event is assumed to have happened: a busy machine delays it by an amount nobody knows.

Hypothesis: the ``ci`` profile (derandomized, no example database) is loaded when ``CI`` is set
or ``HYPOTHESIS_PROFILE=ci``; ``HYPOTHESIS_PROFILE`` names any registered profile.
"""

import fcntl
import os
from pathlib import Path
import subprocess
import sys
import time

from hypothesis import settings
import pytest

LOCK_DIR = os.environ.get('TVC_DOMAIN_LOCK_DIR', '/tmp')
DOMAINS = range(1, 101)            # inside ROS 2's safe range on Linux (0..101)
_held: dict[int, int] = {}         # domain id -> open lock file descriptor, kept until exit


def _lock(domain: int) -> bool:
    """Hold the lock of ``domain``; False if another process holds it."""
    if domain in _held:
        return False
    path = os.path.join(LOCK_DIR, f'tvc-ros-domain-{domain}.lock')
    fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return False
    os.ftruncate(fd, 0)
    os.write(fd, f'{os.getpid()}\n'.encode())
    _held[domain] = fd
    return True


def wait_until(condition, timeout_s: float, what, *, step=None, interval_s: float = 0.02):
    """Until ``condition()`` returns something true, and that: between two tries ``step()``
    (an executor turn, a rig's period) or else a sleep of ``interval_s``. After ``timeout_s``
    an AssertionError says what was awaited: ``what``, or ``what()`` (the state last seen)."""
    deadline = time.monotonic() + timeout_s
    while True:
        got = condition()
        if got:
            return got
        if time.monotonic() >= deadline:
            said = what() if callable(what) else what
            raise AssertionError(f'{said} (waited {timeout_s:g} s)')
        if step is None:
            time.sleep(interval_s)
        else:
            step()


def recorded_so_far(path) -> int:
    """Messages in the finished chunks of a bag still being written (0 before the first): what
    a test waits on to know that a run records."""
    import warnings
    from tvc_core.bag import BagError, BagReader, BagWarning
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', BagWarning)
            return BagReader(str(path)).message_count
    except BagError:
        return 0


def allocate_domain() -> int:
    """A ROS domain id that no other process on this machine holds, held until this one exits."""
    start = os.getpid() % len(DOMAINS)
    for i in range(len(DOMAINS)):
        domain = DOMAINS[(start + i) % len(DOMAINS)]
        if _lock(domain):
            return domain
    raise RuntimeError(f'every ROS domain of {DOMAINS.start}..{DOMAINS.stop - 1} is held by '
                       f'another test run (lock files {LOCK_DIR}/tvc-ros-domain-*.lock)')


os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
if 'ROS_DOMAIN_ID' in os.environ:
    _lock(int(os.environ['ROS_DOMAIN_ID']))
else:
    os.environ['ROS_DOMAIN_ID'] = str(allocate_domain())
os.environ.setdefault('MPLBACKEND', 'Agg')

settings.register_profile('ci', derandomize=True, database=None, print_blob=True)
_profile = os.environ.get('HYPOTHESIS_PROFILE') or ('ci' if os.environ.get('CI') else '')
if _profile:
    settings.load_profile(_profile)


@pytest.fixture(scope='session')
def spare_domain_id():
    """A second ROS domain for the tests that must not meet the HIL runs' nodes."""
    return allocate_domain()


@pytest.fixture(scope='session')
def colcon_workspace(tmp_path_factory):
    """``colcon build`` of ros2_ws/ (what a ROS 2 user does), once per test session: the
    install directory (its ``setup.bash`` puts the packages on the ROS 2 paths)."""
    root = Path(__file__).resolve().parents[1]
    base = tmp_path_factory.mktemp('ws')
    proc = subprocess.run(
        [str(Path(sys.executable).parent / 'colcon'), 'build', '--base-paths',
         str(root / 'ros2_ws' / 'src'), '--build-base', str(base / 'build'), '--install-base',
         str(base / 'install'), '--event-handlers', 'console_direct-'],
        cwd=str(base), capture_output=True, text=True, timeout=300,
        env={**os.environ, 'COLCON_LOG_PATH': str(base / 'log')})
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return base / 'install'


@pytest.fixture(scope='session')
def scenario_runs():
    """Cache of closed-loop runs shared by the tests: key (scenario, controller, sensors)."""
    from tvc_core.scenarios import scenario
    from tvc_core.sim import simulate
    cache = {}

    def get(name: str, controller: str = 'smc', sensors: str = 'realistic', seed: int = 0):
        key = (name, controller, sensors, seed)
        if key not in cache:
            sc = scenario(name, sensors)
            cache[key] = simulate(sc.channels, controller=controller,
                                  duration_s=sc.duration_s, seed=seed,
                                  literal_gains=sc.literal_gains, scenario=name)
        return cache[key]
    return get
