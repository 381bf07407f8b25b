"""Test-suite defaults: DDS stays on loopback, and each run gets its own ROS domain."""

import os

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
if 'ROS_DOMAIN_ID' not in os.environ:
    # distinct per concurrent run (and per xdist worker), inside the safe range 1..100
    worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
    os.environ['ROS_DOMAIN_ID'] = str(1 + (os.getpid() + int(worker[2:] or 0)) % 100)
os.environ.setdefault('MPLBACKEND', 'Agg')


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
