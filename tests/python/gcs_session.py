"""An independent ground station (pymavlink) flying one mission against irland.

The daemon runs with `groundstation.connect=udpout:127.0.0.1:PORT`, a signing key, and
neither automatic take-off nor automatic approach. This script listens on PORT and:
monitors unsigned, lists and reads parameters, checks that an unsigned take-off is
refused, then signs, changes a gain and reads it back, refuses an out-of-range gain,
commands the take-off, follows the states to tracking, commands the approach and sees
the landing and the motors going off.

Exit status 0 on success; otherwise the first failed expectation is printed.
"""

import argparse
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

STATES = ["idle", "start", "departure", "tracking", "approach", "landing", "landed", "lost", "manual"]
# irland's custom_mode numbers start above every ArduPilot mode table.
MODE_BASE = 100


class Session:
    def __init__(self, port, key):
        self.m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        self.key = key
        self.texts = []
        self.states = []
        self.armed = None
        self.next_heartbeat = 0.0

    def heartbeat(self):
        if time.monotonic() >= self.next_heartbeat:
            self.next_heartbeat = time.monotonic() + 1.0
            self.m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def recv(self, timeout=0.2):
        self.heartbeat()
        msg = self.m.recv_match(blocking=True, timeout=timeout)
        if msg is None:
            return None
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.type != mavutil.mavlink.MAV_TYPE_GCS:
            n = msg.custom_mode - MODE_BASE
            state = STATES[n] if 0 <= n < len(STATES) else str(msg.custom_mode)
            if not self.states or self.states[-1] != state:
                self.states.append(state)
            self.armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "STATUSTEXT":
            self.texts.append(msg.text)
        return msg

    def wait(self, what, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.recv()
            if msg is not None and predicate(msg):
                return msg
        raise AssertionError(f"timed out waiting for {what}; states {self.states}, texts {self.texts[-5:]}")

    def command(self, command, p1=0.0, p2=0.0):
        for confirmation in range(3):
            self.m.mav.command_long_send(
                self.m.target_system, self.m.target_component, command, confirmation, p1, p2, 0, 0, 0, 0, 0
            )
            try:
                ack = self.wait(
                    f"COMMAND_ACK {command}",
                    lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                    1.0,
                )
                return ack.result
            except AssertionError:
                continue
        raise AssertionError(f"no COMMAND_ACK for {command}")

    def param(self, name, timeout=2.0):
        return self.wait(
            f"PARAM_VALUE {name}", lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, timeout
        )


def expect(cond, what):
    if not cond:
        raise AssertionError(what)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--key-file", required=True)
    args = ap.parse_args()
    key = bytes.fromhex(open(args.key_file).read().strip())
    s = Session(args.port, key)

    hb = s.wait("vehicle heartbeat", lambda m: m.get_type() == "HEARTBEAT" and m.type != 6, 20)
    s.m.target_system, s.m.target_component = hb.get_srcSystem(), hb.get_srcComponent()
    expect(hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR, f"vehicle type {hb.type}")
    expect(s.states[-1] == "idle", f"starts idle, got {s.states}")
    print("heartbeat from", s.m.target_system, s.m.target_component, "state", s.states[-1])

    # Monitoring and reading parameters need no signature.
    s.m.mav.param_request_list_send(s.m.target_system, s.m.target_component)
    params = {}
    count = None
    deadline = time.monotonic() + 5
    while (count is None or len(params) < count) and time.monotonic() < deadline:
        msg = s.recv()
        if msg is not None and msg.get_type() == "PARAM_VALUE":
            params[msg.param_id] = msg.param_value
            count = msg.param_count
    expect(count is not None and len(params) == count, f"parameter list incomplete: {len(params)} of {count}")
    expect("PID_XY_P" in params and "FS_GCS_ACTION" in params, f"names: {sorted(params)}")
    print(f"{count} parameters, PID_XY_P = {params['PID_XY_P']}")

    # Unsigned commands are refused.
    result = s.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF)
    expect(result == mavutil.mavlink.MAV_RESULT_DENIED, f"unsigned take-off gave {result}")
    time.sleep(0.5)
    expect(s.states[-1] == "idle", f"unsigned take-off moved the vehicle: {s.states}")
    print("unsigned take-off refused")

    s.m.setup_signing(key, sign_outgoing=True)

    s.m.mav.param_set_send(s.m.target_system, s.m.target_component, b"PID_XY_P", 7.5,
                           mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    expect(abs(s.param("PID_XY_P").param_value - 7.5) < 1e-6, "PID_XY_P not set")
    s.m.mav.param_request_read_send(s.m.target_system, s.m.target_component, b"PID_XY_P", -1)
    expect(abs(s.param("PID_XY_P").param_value - 7.5) < 1e-6, "PID_XY_P does not read back")
    s.m.mav.param_set_send(s.m.target_system, s.m.target_component, b"PID_XY_P", 99.0,
                           mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    expect(abs(s.param("PID_XY_P").param_value - 7.5) < 1e-6, "out-of-range set changed PID_XY_P")
    s.wait("refusal text", lambda m: m.get_type() == "STATUSTEXT" and "refused" in m.text, 2)
    print("PID_XY_P set to 7.5 and read back; 99 refused")

    # Our signed replies still arrive: pymavlink checks their signatures now.
    s.wait("position (the pattern in view)", lambda m: m.get_type() == "LOCAL_POSITION_NED", 10)
    # TEMPORARILY_REJECTED (the pattern out of view for a moment) is tried again.
    for _ in range(5):
        result = s.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF)
        if result != mavutil.mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
            break
        time.sleep(0.3)
    expect(result == mavutil.mavlink.MAV_RESULT_ACCEPTED, f"signed take-off gave {result}; texts {s.texts[-3:]}")
    s.wait("tracking", lambda m: s.states[-1] == "tracking", 40)
    expect(s.states[:4] == ["idle", "start", "departure", "tracking"], f"states {s.states}")
    expect(any(t.startswith("state: tracking") for t in s.texts), f"texts {s.texts}")
    print("take-off accepted; states", s.states)

    # A repeated take-off in flight is harmless.
    result = s.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF)
    expect(result == mavutil.mavlink.MAV_RESULT_ACCEPTED and s.states[-1] == "tracking", "duplicate take-off")

    result = s.command(mavutil.mavlink.MAV_CMD_NAV_LAND)
    expect(result == mavutil.mavlink.MAV_RESULT_ACCEPTED, f"approach gave {result}")
    s.wait("landed and disarmed", lambda m: s.states[-1] == "landed" and s.armed is False, 40)
    expect(s.states[3:7] == ["tracking", "approach", "landing", "landed"], f"states {s.states}")
    print("approach accepted; states", s.states, "motors off")


if __name__ == "__main__":
    try:
        main()
    except AssertionError as e:
        print(f"FAILED: {e}", file=sys.stderr)
        sys.exit(1)
