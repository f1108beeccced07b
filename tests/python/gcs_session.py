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
import math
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
        # Every message type the vehicle sent, with its checks' failures.
        self.kinds = {}
        self.bad = []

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
        if msg.get_srcSystem() != 255:
            self.kinds[kind] = self.kinds.get(kind, 0) + 1
            why = check(msg)
            if why:
                self.bad.append(f"{kind}: {why}: {msg}")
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


def finite(*values):
    return all(math.isfinite(v) for v in values)


def check(msg):
    """What is wrong with a message the vehicle sent, per the common dialect; None if fine."""
    L = mavutil.mavlink
    kind = msg.get_type()
    if kind == "BAD_DATA":
        return "does not decode"
    if kind == "HEARTBEAT":
        if not 100 <= msg.custom_mode <= 108:
            return "custom_mode outside irland's 100-108"
        if not msg.base_mode & L.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return "custom mode flag clear"
    elif kind == "SYS_STATUS":
        fence = L.MAV_SYS_STATUS_GEOFENCE
        if msg.onboard_control_sensors_present & fence or msg.onboard_control_sensors_enabled & fence:
            return "a geofence reported"
        if not msg.onboard_control_sensors_health & fence:
            return "a fence breach reported"
        if (msg.onboard_control_sensors_present_extended or msg.onboard_control_sensors_enabled_extended
                or msg.onboard_control_sensors_health_extended):
            return "extended sensors (a parachute?) reported"
        if msg.onboard_control_sensors_enabled & ~msg.onboard_control_sensors_present:
            return "enabled but not present"
    elif kind == "ATTITUDE":
        if not (finite(msg.roll, msg.pitch, msg.yaw) and -math.pi <= msg.yaw <= math.pi):
            return "yaw outside -pi..pi"
        if abs(msg.roll) > math.pi / 2 or abs(msg.pitch) > math.pi / 2:
            return "attitude out of range"
    elif kind == "LOCAL_POSITION_NED":
        if not finite(msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz) or max(abs(msg.x), abs(msg.y), abs(msg.z)) > 10:
            return "position not a few metres from the pattern"
    elif kind == "LANDING_TARGET":
        if msg.frame != L.MAV_FRAME_BODY_FRD:
            return "frame"
    elif kind == "NAMED_VALUE_FLOAT":
        if msg.name not in ("TRK_ERR", "EST_CONF") or not finite(msg.value):
            return "name or value"
    elif kind == "STATUSTEXT":
        if not 0 <= msg.severity <= 7:
            return "severity"
    elif kind == "CURRENT_MODE":
        if not 100 <= msg.custom_mode <= 108:
            return "custom_mode"
    elif kind == "AVAILABLE_MODES":
        if msg.mode_name not in STATES or msg.custom_mode != MODE_BASE + STATES.index(msg.mode_name):
            return "mode name and number"
        if msg.number_modes != len(STATES) or not 1 <= msg.mode_index <= len(STATES):
            return "mode index"
    elif kind == "PARAM_VALUE":
        if msg.param_type != L.MAV_PARAM_TYPE_REAL32 or not finite(msg.param_value):
            return "type or value"
    elif kind == "COMMAND_ACK":
        if msg.result not in (L.MAV_RESULT_ACCEPTED, L.MAV_RESULT_DENIED, L.MAV_RESULT_TEMPORARILY_REJECTED,
                              L.MAV_RESULT_UNSUPPORTED):
            return "result"
    return None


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

    # The modes on request (a read, open to anyone).
    s.m.mav.command_long_send(s.m.target_system, s.m.target_component,
                              mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 435, 0, 0, 0, 0, 0, 0)
    s.wait("AVAILABLE_MODES", lambda m: m.get_type() == "AVAILABLE_MODES" and m.mode_index == 9, 3)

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
    # A landing that drifts off the pad low over the deck goes around (back to approach)
    # at most twice before it lands.
    landing = s.states[3:]
    rounds = (len(landing) - 2) // 2
    expect(
        1 <= rounds <= 3 and landing == ["tracking"] + ["approach", "landing"] * rounds + ["landed"],
        f"states {s.states}",
    )
    print("approach accepted; states", s.states, "motors off")

    # Every message type seen has passed its checks.
    for kind in ["HEARTBEAT", "SYS_STATUS", "ATTITUDE", "LOCAL_POSITION_NED", "LANDING_TARGET", "NAMED_VALUE_FLOAT",
                 "STATUSTEXT", "CURRENT_MODE", "AVAILABLE_MODES", "AVAILABLE_MODES_MONITOR", "PARAM_VALUE",
                 "COMMAND_ACK"]:
        expect(kind in s.kinds, f"never received {kind}: {sorted(s.kinds)}")
    expect(not s.bad, "messages that break the dialect: " + "; ".join(s.bad[:5]))
    print("decoded and checked:", ", ".join(f"{k} {n}" for k, n in sorted(s.kinds.items())))


if __name__ == "__main__":
    try:
        main()
    except AssertionError as e:
        print(f"FAILED: {e}", file=sys.stderr)
        sys.exit(1)
