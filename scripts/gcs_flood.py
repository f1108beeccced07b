"""Flood the daemon's ground-station link, to measure that the control loop does not care.

Listens on PORT (the daemon's `groundstation.connect = "udpout:127.0.0.1:PORT"`), learns
the daemon's address from its first datagram, then sends it garbage, heartbeats,
parameter-list requests and take-off commands as fast as one process can for SECONDS.

    target/pyenv/bin/python scripts/gcs_flood.py 14598 16 &
    RUST_LOG=info irland run --config config/sim.toml --set groundstation.connect=udpout:127.0.0.1:14598

Compare the daemon's `performance:` line with a run without the flood.
"""

import os
import random
import socket
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mav  # noqa: E402


def main():
    port, seconds = int(sys.argv[1]), float(sys.argv[2])
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    _, vehicle = s.recvfrom(4096)
    m = mav.MAVLink(None, srcSystem=200, srcComponent=1)
    packets = [
        m.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(m),
        m.param_request_list_encode(1, 191).pack(m),
        m.command_long_encode(1, 191, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0).pack(m),
        bytes(random.getrandbits(8) for _ in range(60)),
    ]
    s.setblocking(False)
    sent, start = 0, time.time()
    while time.time() - start < seconds:
        for p in packets:
            try:
                s.sendto(p, vehicle)
                sent += 1
            except BlockingIOError:
                pass
        try:
            while True:
                s.recv(4096)
        except BlockingIOError:
            pass
    print(f"flood: {sent} datagrams in {seconds:.0f} s = {sent / seconds:.0f}/s", file=sys.stderr)


if __name__ == "__main__":
    main()
