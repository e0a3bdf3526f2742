"""Runs a servoJ loop and a servoL loop (125 commands at 8 ms each) through ur-rtde's
RTDEControlInterface, then prints JSON with the commanded and reached joints and poses."""
import json
import sys
import time

import rtde_control
import rtde_receive

host = sys.argv[1]
c = rtde_control.RTDEControlInterface(host)
r = rtde_receive.RTDEReceiveInterface(host, 125.0, ["timestamp", "actual_q", "actual_TCP_pose", "safety_status_bits"])
out = {"running": c.isProgramRunning()}

q0 = r.getActualQ()
q_goal = list(q0)
for i in range(125):
    t0 = c.initPeriod()
    q = list(q0)
    q[0] += 0.2 * (i + 1) / 125.0
    q[5] -= 0.2 * (i + 1) / 125.0
    q_goal = q
    ok = c.servoJ(q, 0.5, 0.5, 0.008, 0.1, 300)
    assert ok, "servoJ refused"
    c.waitPeriod(t0)
time.sleep(0.5)
out["servoj_goal"] = q_goal
out["servoj_reached"] = r.getActualQ()

p0 = r.getActualTCPPose()
p_goal = list(p0)
for i in range(125):
    t0 = c.initPeriod()
    p = list(p0)
    p[0] += 0.05 * (i + 1) / 125.0
    p[2] += 0.03 * (i + 1) / 125.0
    p_goal = p
    assert c.servoL(p, 0.5, 0.5, 0.008, 0.1, 300), "servoL refused"
    c.waitPeriod(t0)
time.sleep(0.5)
out["servol_goal"] = p_goal
out["servol_reached"] = r.getActualTCPPose()
out["servostop"] = c.servoStop(2.0)
out["protective"] = r.isProtectiveStopped()
c.stopScript()
# The program ends within a controller cycle or two; wait on it, 5 s at most.
deadline = time.monotonic() + 5.0
while c.isProgramRunning() and time.monotonic() < deadline:
    time.sleep(0.01)
out["running_after_stop"] = c.isProgramRunning()
c.disconnect()
r.disconnect()
print(json.dumps(out))
