"""Shared pieces of the deploy tests: a free loopback UDP port, the shipped policy."""

import socket
from pathlib import Path

import pytest

SHIPPED = str(Path(__file__).resolve().parents[2] / "checkpoints" / "shac_quick")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def shipped() -> str:
    return SHIPPED


@pytest.fixture
def port() -> int:
    return free_udp_port()


@pytest.fixture
def udp_port() -> int:
    """A second free port (a detector's stream)."""
    return free_udp_port()
