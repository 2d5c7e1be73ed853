"""Shared fixtures: the paper's vehicle hovering at 1 m; a client of a test module's SITL; processes
started by a test and killed after it."""
import pytest

from support.processes import Process
from support.sitl import Client
from vehicle import Params, hover_rotor_speed_radps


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
