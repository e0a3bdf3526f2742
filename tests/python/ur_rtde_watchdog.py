"""Sets ur-rtde's RTDE watchdog (2 Hz: a stalled Python process must not trip it while it
kicks), servos joint 0 by 0.124 rad over 0.5 s, kicks it alone for 0.3 s, then stops writing
and waits for the program to stop (5 s at most); prints JSON: how far joint 0 moved while
servoing (a distance, not a speed, so a host that stalls the simulator for tens of
milliseconds does not hide the motion), running while kicked, running and joint speeds
after."""
import json
import sys
import time

import rtde_control
import rtde_receive

host = sys.argv[1]
c = rtde_control.RTDEControlInterface(host)
r = rtde_receive.RTDEReceiveInterface(host, 125.0, ["timestamp", "actual_q", "actual_qd", "runtime_state"])
assert c.setWatchdog(2.0)
q0 = r.getActualQ()
# Each servoJ writes the watched register too; then kickWatchdog alone keeps the program up.
for i in range(62):
    t0 = c.initPeriod()
    q = list(q0)
    q[0] += 0.002 * (i + 1)
    c.servoJ(q, 0.5, 0.5, 0.008, 0.1, 300)
    c.waitPeriod(t0)
moved_before = abs(r.getActualQ()[0] - q0[0])
running_while_kicked = True
for i in range(40):
    t0 = c.initPeriod()
    c.kickWatchdog()
    running_while_kicked = running_while_kicked and c.isProgramRunning()
    c.waitPeriod(t0)
deadline = time.monotonic() + 5.0
while c.isProgramRunning() and time.monotonic() < deadline:
    time.sleep(0.01)
# The arm comes to rest after the stop.
time.sleep(0.5)
out = {
    "running_while_kicked": running_while_kicked,
    "moved_before": moved_before,
    "running_after": c.isProgramRunning(),
    "runtime_state_after": r.getRuntimeState(),
    "qd_after": r.getActualQd(),
}
r.disconnect()
try:
    c.disconnect()
except Exception:
    pass
print(json.dumps(out))
