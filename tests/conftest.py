"""Shared fixtures: the paper's vehicle hovering at 1 m; a client of a test module's SITL; processes
started by a test and killed after it."""
import signal

import pytest

from support.processes import Process
from support.sitl import Client
from vehicle import Params, hover_rotor_speed_radps


def pytest_configure(config):
    """The suite's processes get SIGINT as a terminal's foreground command does. A suite started
    in the background by a non-interactive shell (`make test &`, nohup, some CI runners) inherits
    SIGINT ignored, and so would every process a test starts: Python then installs no
    KeyboardInterrupt handler, and a test's Ctrl-C to the command line (test_gcs_cli) is lost while
    the run goes on to its end. A Python handler here is reset to the default in each child's exec."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def hover_params() -> Params:
    """The paper's vehicle at 1 m, level, rotors at the hover speed."""
    p = Params()
    return p.replace("initial", pos_enu_m=(0.0, 0.0, 1.0), rotor_radps=(hover_rotor_speed_radps(p.airframe),) * 4)


@pytest.fixture
def client(sitl):
    """A pymavlink client of the SITL of the test module's `sitl` fixture, after a reset."""
    c = Client(sitl.addr)
    c.reset()
    yield c
    c.close()


@pytest.fixture
def spawn():
    """spawn(*argv) -> a started `python argv...` Process; all are killed after the test."""
    started: list[Process] = []

    def make(*argv: str) -> Process:
        started.append(Process(*argv))
        return started[-1]
    yield make
    for p in started:
        p.kill()
