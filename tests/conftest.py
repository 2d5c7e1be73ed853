"""Shared test helpers: the paper's vehicle hovering at 1 m, and a free loopback port."""
import socket

import pytest

from vehicle import Params, hover_rotor_speed_radps


@pytest.fixture
def hover_params() -> Params:
    """The paper's vehicle at 1 m, level, rotors at the hover speed."""
    p = Params()
    return p.replace("initial", pos_enu_m=(0.0, 0.0, 1.0), rotor_radps=(hover_rotor_speed_radps(p.airframe),) * 4)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
