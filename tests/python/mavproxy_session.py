"""MAVProxy, headless, flying one signed mission against irland with the documented
commands (docs/groundstation.md).

The daemon runs with `groundstation.connect=udpout:127.0.0.1:PORT`, the signing key made
from PASSPHRASE, and neither automatic take-off nor automatic approach. This script starts
MAVProxy listening on PORT with its console on a pipe, and types:

    signing key "PASSPHRASE"
    param fetch                 (complete within 3 s)
    param set PID_XY_P 8.5
    param show PID_XY_P
    takeoff 0.25                (MIS_TKOFF_ALT)
    mode 104                    (approach: irland's land)

It waits for each answer, then checks what a careful operator would: no ArduCopter mode
names for irland's states, no fence breach, no "Arming checks disabled", no parameter
time-out, and the landing with the motors off.

Exit status 0 on success; otherwise the first failed expectation and MAVProxy's output.
"""

import argparse
import os
import queue
import subprocess
import sys
import tempfile
import threading
import time

ARDUCOPTER_MODES = ["STABILIZE", "ACRO", "ALT_HOLD", "AUTO", "GUIDED", "LOITER", "RTL", "CIRCLE", "LAND",
                    "DRIFT", "SPORT", "FLIP", "AUTOTUNE", "POSHOLD", "BRAKE", "THROW", "SMART_RTL"]
WARNINGS = ["fence breach", "Arming checks disabled", "timeout", "Timeout"]


class MavProxy:
    def __init__(self, mavproxy, port, state_dir):
        self.p = subprocess.Popen(
            [mavproxy, f"--master=udpin:127.0.0.1:{port}", f"--state-basedir={state_dir}", "--nodtr"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.lines = queue.Queue()
        self.seen = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.p.stdout:
            self.lines.put(line.rstrip("\n"))

    def type(self, command):
        self.seen.append(f"<<< {command}")
        self.p.stdin.write(command + "\n")
        self.p.stdin.flush()

    def expect(self, text, timeout):
        """Waits for a line containing `text`; returns the seconds it took."""
        start = time.monotonic()
        while time.monotonic() - start < timeout:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(line)
            if text in line:
                return time.monotonic() - start
        raise AssertionError(f"no {text!r} within {timeout} s")

    def close(self):
        self.p.terminate()
        try:
            self.p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.p.kill()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--passphrase", required=True)
    ap.add_argument("--mavproxy", default=os.path.join(os.path.dirname(sys.executable), "mavproxy.py"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as state:
        m = MavProxy(args.mavproxy, args.port, state)
        try:
            m.expect("Detected vehicle", 20)
            m.type(f'signing key "{args.passphrase}"')
            m.expect("Setup signing key", 5)
            m.type("param fetch")
            took = m.expect("Received", 10)
            assert took <= 3.0, f"param fetch took {took:.1f} s"
            m.type("param set PID_XY_P 8.5")
            for attempt in range(10):
                time.sleep(0.5)
                m.type("param show PID_XY_P")
                try:
                    m.expect("8.5", 0.5)
                    break
                except AssertionError:
                    if attempt == 9:
                        raise
            m.type("takeoff 0.25")
            m.expect("state: tracking", 30)
            m.type("mode 104")
            m.expect("state: landed", 40)
        except AssertionError as e:
            print(f"FAILED: {e}")
            print("\n".join(m.seen[-60:]))
            m.close()
            return 1
        time.sleep(1.0)
        m.close()
        while not m.lines.empty():
            m.seen.append(m.lines.get())
    out = "\n".join(m.seen)
    problems = [w for w in WARNINGS if w in out]
    prompts = [line.split(">")[0] for line in m.seen if ">" in line and not line.startswith("<<<")]
    borrowed = sorted({p.strip() for p in prompts if p.strip() in ARDUCOPTER_MODES})
    if problems or borrowed:
        print(f"FAILED: warnings {problems}, ArduCopter mode names {borrowed}")
        print(out[-4000:])
        return 1
    print("mavproxy session ok: param fetch %.1f s" % took)
    if os.environ.get("IRLAND_VERBOSE"):
        print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
