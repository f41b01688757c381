"""The live loop's input budget (mavlink_bridge/runner.py): input waits its turn, in order, and none is lost.

A real Vehicle and a real Network on loopback, driven by :meth:`Runner.handle_input` without the loop's clock: the
oracle is the order and the count of what a client sent, not a time.
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge.endpoints import RX_BATCH, Network
from mavlink_bridge.runner import Runner
from mavlink_bridge.vehicle import Vehicle

M = mavlink2
pytestmark = pytest.mark.network


@pytest.fixture
def loop():
    """(runner, vehicle, client socket, listen address): a vehicle listening on a loopback port."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    addr = probe.getsockname()
    probe.close()
    net = Network(1, 1, [], listens=[addr])
    vehicle = Vehicle()
    runner = Runner(vehicle, net, status=False)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    yield runner, vehicle, client, addr
    client.close()
    net.close()
    vehicle.close()


def _send_overrides(client, addr, n: int) -> None:
    """``n`` RC overrides from system 255, one a datagram, channel 1 at 1000 + i us (the order oracle)."""
    mav = M.MAVLink(None, 255, 190)
    for i in range(n):
        chans = [1000 + i] + [65535] * 7 + [0] * 10
        client.sendto(M.MAVLink_rc_channels_override_message(1, 1, *chans).pack(mav), addr)
        mav.seq = (mav.seq + 1) & 0xFF


def test_a_spent_budget_handles_one_item_and_keeps_the_rest_in_order(loop):
    runner, vehicle, client, addr = loop
    n = 120                      # fewer than RX_BATCH: one poll reads them all; well inside the kernel's queue
    assert n < RX_BATCH
    _send_overrides(client, addr, n)
    pwm = vehicle.pwm_in_use     # {channel: us} the vehicle flies with
    # a budget already spent: each call handles exactly one datagram (progress), oldest first
    for k in range(1, 11):
        assert runner.handle_input(1.0, until=time.monotonic() - 1.0) == 1
        assert vehicle.counters["rx_packets"] == k
        assert pwm()[1] == 1000 + k - 1
    # a generous budget: the rest, in order, with nothing lost
    assert runner.handle_input(0.0, until=time.monotonic() + 60.0) == n - 10
    assert vehicle.counters["rx_packets"] == n
    assert pwm()[1] == 1000 + n - 1
    assert runner.net.kernel_dropped == 0


def test_the_network_is_read_only_when_nothing_waits(loop):
    runner, vehicle, client, addr = loop
    _send_overrides(client, addr, 3)
    assert runner.handle_input(1.0, until=time.monotonic() - 1.0) == 1
    _send_overrides(client, addr, 1)        # arrives while two of the first three still wait
    assert runner.handle_input(0.0, until=time.monotonic() + 60.0) == 2
    assert vehicle.counters["rx_packets"] == 3 and vehicle.pwm_in_use()[1] == 1002
    # the late one is read on the next call: after the ones before it
    assert runner.handle_input(1.0, until=time.monotonic() + 60.0) == 1
    assert vehicle.counters["rx_packets"] == 4
    assert vehicle.pwm_in_use()[1] == 1000
