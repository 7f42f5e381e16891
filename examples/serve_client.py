"""Example client of `bil serve`: a robot's 50 Hz loop, here fed by a recorded episode's follower states.

    bil serve runs/prop1 --port 8765 &
    python examples/serve_client.py --port 8765 --data data/b --episode 0
"""

import argparse
import socket
import time

from bilateral_il.data import load_dataset
from bilateral_il.runtime.serve import COMMAND, RESET, read_reply, state_message

p = argparse.ArgumentParser()
p.add_argument("--host", default="127.0.0.1")
p.add_argument("--port", type=int, default=8765)
p.add_argument("--data", required=True)
p.add_argument("--episode", type=int, default=0)
args = p.parse_args()

episode = load_dataset(args.data)[args.episode]
follower = episode.follower[:: int(episode.fps * 0.02)]  # one state per 20 ms model period
with socket.create_connection((args.host, args.port)) as sock:
    sock.sendall(RESET)
    for t, state in enumerate(follower):
        t0 = time.perf_counter()
        sock.sendall(state_message(t, state))
        kind, command = read_reply(sock, len(state))
        if kind != COMMAND:
            raise SystemExit(f"server said {kind!r}: {command}")
        if t % 50 == 0:
            print(f"t={t:4d}  leader command j1.pos {command[0]:+.4f} rad  ({1000 * (time.perf_counter() - t0):.2f} ms)")
        time.sleep(max(0.0, 0.02 - (time.perf_counter() - t0)))  # the robot's 50 Hz loop
