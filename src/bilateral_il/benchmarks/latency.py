"""Inference latency: one policy step of a hierarchical model (Proposed I, CPU, batch 1) and a round trip through
the policy server on loopback; p99 over many steps."""

from __future__ import annotations

import socket
import tempfile
import time
from pathlib import Path

import numpy as np

from ..data import Episode
from ..models import GOALS, ModelConfig
from ..runtime.policy import Policy
from ..runtime.serve import COMMAND, RESET, PolicyServer, read_reply, state_message
from ..training import TrainConfig, train_layer
from ..training.runs import write_hierarchy_manifest

STEPS = 2000


def _tiny_hierarchy(root: Path) -> Path:
    """A Proposed I run at the paper's experiment-2 sizes (upper 120, lower 100), trained for one epoch on waves."""
    t = np.arange(2000) / 1000
    f = np.stack([np.sin(2 * np.pi * 0.5 * t + k) for k in range(9)], axis=1)
    episodes = [Episode(1000.0, f * (1 + 0.1 * i), f, "waves") for i in range(3)]
    cfg = TrainConfig(epochs=1, checkpoint_every=1, val_fraction=0.34)
    train_layer(root / "upper", episodes, ModelConfig("lstm", "upper1", 3, {"hidden": 120}), cfg, 20, progress=False)
    train_layer(root / "lower", episodes, ModelConfig("lstm", "f2fl", 3, {"hidden": 100}, GOALS["prop1"]), cfg,
                progress=False)
    write_hierarchy_manifest(root, "prop1", "f2fl")
    return root


def latency_p99_ms(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp:
        run = _tiny_hierarchy(Path(tmp) / "prop1")
        policy = Policy(run)
        states = rng.normal(0, 0.1, (STEPS, 9))
        times = []
        for t, s in enumerate(states):
            t0 = time.perf_counter()
            policy.step(s, t)
            times.append(time.perf_counter() - t0)
        server = PolicyServer(run, port=0, watchdog_s=5.0)
        server.serve_in_background()
        rtt = []
        with socket.create_connection(server.server_address) as sock:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.sendall(RESET)
            for t, s in enumerate(states):
                t0 = time.perf_counter()
                sock.sendall(state_message(t, s))
                kind, _ = read_reply(sock, 9)
                rtt.append(time.perf_counter() - t0)
                assert kind == COMMAND
        server.shutdown()
        server.server_close()
    return {"policy_step_p99_ms": float(1000 * np.percentile(times, 99)),
            "serve_roundtrip_p99_ms": float(1000 * np.percentile(rtt, 99))}
