"""Drive `regen xarm sim-controller` with the official UFACTORY `xarm-python-sdk`.

Usage: xarm_sdk_check.py --port CONTROL --report-ports NORMAL,RICH,REAL --out RESULT.json

The SDK hard-codes port 502 and the report ports 30001-30003. Port 502 needs root, so for free
high ports this script (a) sets `XCONF.SocketConf.TCP_CONTROL_PORT`, which the SDK reads at
connect time, and (b) wraps the `SocketPort` class that `xarm.x3.base` uses so that a connection
to report port 3000x goes to the port given here instead. The SDK's report parser keys on the
literal numbers 30001-30003, which therefore stay unchanged inside the SDK. Nothing else of the
SDK is touched: every frame on the wire is the SDK's own.

Exit codes: 0 all checks passed, 1 a check failed (the reason is in the result file and on
stderr), 2 the SDK is not installed. The result file holds the return code of every SDK call and
(joints, pose) samples that the Rust test compares with our forward kinematics.
"""

import argparse
import json
import math
import sys
import time

try:
    import xarm
    from xarm.core.config.x_config import XCONF
    import xarm.x3.base as sdk_base
    from xarm.wrapper import XArmAPI
except ImportError as e:  # pragma: no cover - reported to the Rust test
    print(f"No module named xarm: {e}", file=sys.stderr)
    sys.exit(2)

STANDARD_REPORT_PORTS = (30001, 30002, 30003)


class CheckFailed(Exception):
    pass


def redirect_ports(control, reports):
    XCONF.SocketConf.TCP_CONTROL_PORT = control
    mapping = dict(zip(STANDARD_REPORT_PORTS, reports))
    real_socket_port = sdk_base.SocketPort

    def socket_port(server_ip, server_port, *args, **kwargs):
        return real_socket_port(server_ip, mapping.get(server_port, server_port), *args, **kwargs)

    sdk_base.SocketPort = socket_port


class Run:
    def __init__(self):
        self.calls = {}
        self.samples = []
        self.checks = []

    def call(self, name, code):
        """Records an SDK return code (an int, or a tuple whose first item is the code)."""
        c = code[0] if isinstance(code, (tuple, list)) else code
        self.calls[name] = c
        if c != 0:
            raise CheckFailed(f"{name} returned code {c} ({code!r})")
        return code

    def check(self, what, ok, detail=""):
        self.checks.append({"check": what, "ok": bool(ok), "detail": detail})
        if not ok:
            raise CheckFailed(f"{what}: {detail}")

    def sample(self, arm, label):
        code, pose = arm.get_position(is_radian=True)
        self.call(f"get_position[{label}]", code)
        code, joints = arm.get_servo_angle(is_radian=True)
        self.call(f"get_servo_angle[{label}]", code)
        self.samples.append({"label": label, "joints": list(joints[:7]), "pose": list(pose)})
        return pose, joints


def wait_for(what, pred, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    raise CheckFailed(f"timed out waiting for {what}")


def state_of(arm):
    code, state = arm.get_state()
    return state if code == 0 else None


def angle_diff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def drive(arm, run, report_type):
    run.check("connected", arm.connected)
    wait_for("the first reports", lambda: arm.arm.reported and arm.version_number != (0, 0, 0))
    run.check("version 2.5.5", tuple(arm.version_number) == (2, 5, 5), repr(arm.version))
    code, sn = arm.get_robot_sn()
    run.call("get_robot_sn", code)
    run.check("serial number", str(sn).startswith("XS1304"), repr(sn))

    run.call("clean_warn", arm.clean_warn())
    run.call("clean_error", arm.clean_error())
    run.call("motion_enable", arm.motion_enable(enable=True))
    run.call("set_mode(0)", arm.set_mode(0))
    run.call("set_state(0)", arm.set_state(0))
    wait_for("state 2 (ready)", lambda: state_of(arm) == 2)
    wait_for("ready in the reports", lambda: arm.state == 2 and arm.mode == 0)
    start, _ = run.sample(arm, "start")

    # set_position with wait: a 50 mm / -30 mm line at 200 mm/s.
    target = [start[0] + 50.0, start[1], start[2] - 30.0, start[3], start[4], start[5]]
    t0 = time.monotonic()
    run.call("set_position(wait=True)", arm.set_position(*target, speed=200, mvacc=2000, wait=True, is_radian=True))
    took = time.monotonic() - t0
    pose, _ = run.sample(arm, "after set_position")
    err = math.dist(pose[:3], target[:3])
    run.check("set_position reached the target", err < 0.5, f"{err:.3f} mm off, pose {pose}")
    dist = math.dist(start[:3], target[:3])
    run.check("set_position took about distance/speed", took >= 0.8 * dist / 200.0, f"{took:.3f} s for {dist:.1f} mm")
    run.check("state 2 after the move", state_of(arm) == 2)

    # set_servo_angle with wait.
    _, joints = arm.get_servo_angle(is_radian=True)
    goal = list(joints[:7])
    goal[0] += 0.3
    goal[3] -= 0.2
    run.call("set_servo_angle(wait=True)", arm.set_servo_angle(angle=goal, speed=1.0, mvacc=10.0, wait=True, is_radian=True))
    _, joints = run.sample(arm, "after set_servo_angle")
    worst = max(abs(a - b) for a, b in zip(joints, goal))
    run.check("set_servo_angle reached the target", worst < 1e-3, f"{worst:.2e} rad off")

    # Mode 1: stream 60 servo_cartesian steps of 1 mm at 100 Hz.
    run.call("set_mode(1)", arm.set_mode(1))
    run.call("set_state(0) in mode 1", arm.set_state(0))
    wait_for("ready in mode 1", lambda: state_of(arm) == 2 and arm.mode == 1)
    code, pose = arm.get_position(is_radian=True)
    run.call("get_position[servo start]", code)
    base = list(pose)
    for i in range(1, 61):
        p = list(base)
        p[2] = base[2] + i * 1.0
        p[1] = base[1] + i * 0.5
        run.call("set_servo_cartesian", arm.set_servo_cartesian(p, is_radian=True))
        time.sleep(0.01)
    pose, _ = run.sample(arm, "after servo_cartesian")
    want = [base[0], base[1] + 30.0, base[2] + 60.0]
    err = math.dist(pose[:3], want)
    run.check("servo_cartesian streamed to the target", err < 0.5, f"{err:.3f} mm off, pose {pose}")
    run.check("orientation kept while streaming", all(angle_diff(a, b) < 1e-3 for a, b in zip(pose[3:], base[3:])), f"{pose[3:]} vs {base[3:]}")

    # Mode 1 joint streaming (set_servo_angle_j), a few small steps.
    _, joints = arm.get_servo_angle(is_radian=True)
    q = list(joints[:7])
    for _ in range(10):
        q[6] += 0.005
        run.call("set_servo_angle_j", arm.set_servo_angle_j(q, is_radian=True))
        time.sleep(0.01)
    _, joints = run.sample(arm, "after servo_angle_j")
    run.check("servo_angle_j moved J7", abs(joints[6] - q[6]) < 1e-4, f"{joints[6]} vs {q[6]}")

    # Gripper through the RS485 / Modbus-RTU tunnel.
    run.call("set_gripper_mode", arm.set_gripper_mode(0))
    run.call("set_gripper_enable", arm.set_gripper_enable(True))
    run.call("set_gripper_speed", arm.set_gripper_speed(5000))
    run.call("set_gripper_position(400, wait=True)", arm.set_gripper_position(400, wait=True))
    code, pos = arm.get_gripper_position()
    run.call("get_gripper_position", code)
    run.check("gripper at 400", pos is not None and abs(pos - 400) <= 1, repr(pos))
    run.call("set_gripper_position(850, wait=True)", arm.set_gripper_position(850, wait=True))
    code, pos = arm.get_gripper_position()
    run.call("get_gripper_position[open]", code)
    run.check("gripper open", pos is not None and abs(pos - 850) <= 1, repr(pos))
    code, err = arm.get_gripper_err_code()
    run.call("get_gripper_err_code", code)
    run.check("no gripper error", err == 0, repr(err))

    # A servo jump of 200 mm is far beyond 1200 mm/s: controller error C60, state 4, mode 0.
    code, pose = arm.get_position(is_radian=True)
    jump = list(pose)
    jump[0] -= 200.0
    arm.set_servo_cartesian(jump, is_radian=True)
    wait_for("error C60 from get_err_warn_code", lambda: arm.get_err_warn_code()[1][0] == 60)
    run.check("state 4 after the error", state_of(arm) == 4)
    if report_type != "real":  # the "real" report carries no error code
        wait_for("error C60 in the reports", lambda: arm.error_code == 60)
    run.call("clean_error[C60]", arm.clean_error())
    wait_for("the error cleared", lambda: arm.get_err_warn_code()[1][0] == 0)
    if report_type != "real":
        wait_for("the error cleared in the reports", lambda: arm.error_code == 0)
    run.call("motion_enable[after error]", arm.motion_enable(enable=True))
    run.call("set_mode(0)[after error]", arm.set_mode(0))
    run.call("set_state(0)[after error]", arm.set_state(0))
    wait_for("ready again", lambda: state_of(arm) == 2)
    run.sample(arm, "after clean_error")

    # Emergency stop: SET_STATE(4), state 4, nothing moves.
    code, pose = arm.get_position(is_radian=True)
    arm.set_position(pose[0], pose[1], pose[2] + 80.0, pose[3], pose[4], pose[5], speed=50, wait=False, is_radian=True)
    time.sleep(0.3)
    arm.emergency_stop()
    run.calls["emergency_stop"] = 0
    run.check("state 4 after emergency_stop", state_of(arm) == 4)
    stopped, _ = run.sample(arm, "after emergency_stop")
    time.sleep(0.3)
    later, _ = run.sample(arm, "after emergency_stop + 0.3 s")
    run.check("the arm stays put after the stop", math.dist(stopped[:3], later[:3]) < 1e-3, f"{stopped} -> {later}")
    run.check("the move was cut short", later[2] < pose[2] + 79.0, f"z {later[2]} vs target {pose[2] + 80.0}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=502)
    ap.add_argument("--report-ports", default="30001,30002,30003")
    ap.add_argument("--report-type", default="rich", choices=["rich", "normal", "real"])
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    reports = tuple(int(p) for p in args.report_ports.split(","))
    if args.port != 502 or reports != STANDARD_REPORT_PORTS:
        redirect_ports(args.port, reports)

    run = Run()
    result = {"sdk_version": getattr(xarm, "__version__", None), "report_type": args.report_type}
    arm = None
    try:
        arm = XArmAPI(args.host, is_radian=True, forbid_uds=True, report_type=args.report_type)
        result["version"] = arm.version
        drive(arm, run, args.report_type)
        result["ok"] = True
    except CheckFailed as e:
        result["ok"] = False
        result["failure"] = str(e)
    except Exception as e:  # an SDK exception is a failure too, with its type
        result["ok"] = False
        result["failure"] = f"{type(e).__name__}: {e}"
    finally:
        if arm is not None:
            try:
                arm.disconnect()
            except Exception:
                pass
    result.update(calls=run.calls, samples=run.samples, checks=run.checks)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    if not result["ok"]:
        print(f"xarm_sdk_check failed: {result['failure']}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
