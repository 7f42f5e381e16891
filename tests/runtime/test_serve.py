"""The policy server: commands over TCP equal the in-process policy's, bad messages get an error while other
clients are served, and a silent loop is told to stop."""

import socket
import struct
import time

import numpy as np
import pytest

from bilateral_il.benchmarks.latency import _tiny_hierarchy
from bilateral_il.runtime.policy import Policy
from bilateral_il.runtime.serve import COMMAND, ERROR, RESET, STATE, STOP, PolicyServer, read_reply, state_message


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    run = _tiny_hierarchy(tmp_path_factory.mktemp("serve") / "prop1")
    srv = PolicyServer(run, port=0, watchdog_s=0.3)
    srv.serve_in_background()
    yield srv
    srv.shutdown()
    srv.server_close()


def _connect(server):
    sock = socket.create_connection(server.server_address, timeout=5)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


def test_commands_equal_the_in_process_policy(server):
    policy = Policy(server.run)
    states = np.random.default_rng(0).normal(0, 0.1, (30, 9))
    with _connect(server) as sock:
        sock.sendall(RESET)
        for t, s in enumerate(states):
            sock.sendall(state_message(t, s))
            kind, command = read_reply(sock, 9)
            assert kind == COMMAND
            np.testing.assert_allclose(command, policy.step(s, t), atol=1e-12)


def test_bad_message_gets_an_error_and_others_are_served(server):
    with _connect(server) as bad, _connect(server) as good:
        bad.sendall(STATE + struct.pack("<I", 0) + np.zeros(3).tobytes())  # 3 values where 9 are due
        kind, text = read_reply(bad, 9)
        assert kind == ERROR and "expected 77" in text
        good.sendall(RESET + state_message(0, np.zeros(9)))
        assert read_reply(good, 9)[0] == COMMAND
        bad.sendall(state_message(1, np.zeros(9)))  # the bad client can carry on
        assert read_reply(bad, 9)[0] == COMMAND


def test_a_silent_loop_is_told_to_stop(server):
    with _connect(server) as sock:
        sock.sendall(RESET + state_message(0, np.zeros(9)))
        assert read_reply(sock, 9)[0] == COMMAND
        time.sleep(0.5)  # longer than the 0.3 s watchdog
        assert sock.recv(1) == STOP
