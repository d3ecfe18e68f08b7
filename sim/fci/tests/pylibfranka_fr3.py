"""An unmodified libfranka 0.21 client (pylibfranka, FCI protocol version 10) against
`unstuck-fci --arm fr3`: connect, states, the setters, a joint velocity and a joint position
motion, torque control (zero torque, a pulse on one joint), a torque jump the robot's reflex
refuses with its error flags, automatic error recovery, and a motion after it.

Usage: python pylibfranka_fr3.py ADDRESS Q0 LOAD [STALLS] (Q0: 7 comma-separated radians; LOAD:
kg at the flange declared with set_load before the torque steps; STALLS: how many motions may
end in a reflex a late client causes, each then recovered and run again: on a loaded machine
a client that misses 20 cycles in a row is stopped with communication_constraints_violation,
and a position command that arrives a cycle late, after the robot extrapolated the previous
one, is a step back the robot refuses as a motion generator discontinuity, as on the robot).
Every check raises on failure; the script prints one `ok <step>` line per step and exits 0 when
all hold.
"""

import math
import sys

import pylibfranka as franka


def check(cond, what):
    if not cond:
        raise AssertionError(what)


def max_abs_diff(a, b):
    return max(abs(x - y) for x, y in zip(a, b))


def fresh(robot):
    """The current state. libfranka's read_once returns the newest state in its socket, and
    while a blocking call (a recovery, a setter) waited the socket filled with states the
    kernel then stopped accepting: the first read drains those, the second waits for a new
    one."""
    robot.read_once()
    return robot.read_once()


STALLS = [0]
LATE_CLIENT_REFLEXES = (
    "communication_constraints_violation",
    "joint_motion_generator_velocity_discontinuity",
    "joint_motion_generator_acceleration_discontinuity",
)


def motion(robot, run):
    """run(), again after a recovery when the robot stopped it for a late client's reflex (at
    most STALLS[0] times in the whole script)."""
    while True:
        try:
            return run()
        except franka.ControlException as e:
            late = any(flag in str(e) for flag in LATE_CLIENT_REFLEXES)
            if not late or STALLS[0] <= 0:
                raise
            STALLS[0] -= 1
            print(f"stalled (the robot's reflex), recovering: {e}", flush=True)
            robot.automatic_error_recovery()


def control_loop(ctrl, duration, command):
    """Reads each state and writes command(t, state) until t, the time summed from the states'
    dt, reaches `duration` s; that last command is marked motion_finished."""
    t = 0.0
    while True:
        state, dt = ctrl.readOnce()
        t += dt.to_sec()
        out = command(t, state)
        if t >= duration:
            out.motion_finished = True
            ctrl.writeOnce(out)
            return
        ctrl.writeOnce(out)


def velocity_bump(robot, joint, height, duration):
    """A smooth velocity bump on one joint: h/2 (1 - cos 2 pi t / T), ended at rest. Returns
    the joint positions at its first state."""
    ctrl = robot.start_joint_velocity_control(franka.ControllerMode.JointImpedance)
    start = []

    def command(t, state):
        if not start:
            start.extend(state.q)
        dq = [0.0] * 7
        if t < duration:
            dq[joint] = height / 2.0 * (1.0 - math.cos(2.0 * math.pi * t / duration))
        return franka.JointVelocities(dq)

    control_loop(ctrl, duration, command)
    return start


def position_move(robot, joint, delta, duration):
    """q_c = q_start + delta (1 - cos pi t / T) / 2 on one joint, from where the robot holds."""
    ctrl = robot.start_joint_position_control(franka.ControllerMode.JointImpedance)
    start = []

    def command(t, state):
        if not start:
            start.extend(state.q_d)
        q = list(start)
        s = min(t / duration, 1.0)
        q[joint] += delta * (1.0 - math.cos(math.pi * s)) / 2.0
        return franka.JointPositions(q)

    control_loop(ctrl, duration, command)
    return start


def torque_run(robot, duration, tau_of_t):
    """Torque control for `duration` s with tau_of_t(t); returns the states seen."""
    ctrl = robot.start_torque_control()
    states = []

    def command(t, state):
        states.append(state)
        return franka.Torques(tau_of_t(t))

    control_loop(ctrl, duration, command)
    return states


def main():
    address = sys.argv[1]
    q0 = [float(x) for x in sys.argv[2].split(",")]
    load = float(sys.argv[3])
    STALLS[0] = int(sys.argv[4]) if len(sys.argv) > 4 else 0

    robot = franka.Robot(address, franka.RealtimeConfig.kIgnore)
    state = fresh(robot)
    check(state.robot_mode == franka.RobotMode.Idle, f"idle at start: {state.robot_mode}")
    check(max_abs_diff(state.q, q0) < 1e-3, f"q = q0: {list(state.q)} vs {q0}")
    check(not state.current_errors, f"no errors: {state.current_errors}")
    check(state.m_ee == 0.0, f"the FR3 without a hand: m_ee = {state.m_ee}")
    print("ok connect and read the state", flush=True)

    # The setters.
    robot.set_collision_behavior([20.0] * 7, [20.0] * 7, [20.0] * 6, [20.0] * 6)
    robot.set_joint_impedance([3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0])
    robot.set_cartesian_impedance([3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0])
    identity = [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]
    robot.set_K(identity)
    ne_t_ee = list(identity)
    ne_t_ee[14] = 0.1
    robot.set_EE(ne_t_ee)
    robot.set_load(0.0, [0.0, 0.0, 0.0], [0.0] * 9)
    state = fresh(robot)
    check(abs(state.NE_T_EE[14] - 0.1) < 1e-6, f"NE_T_EE set: {list(state.NE_T_EE)}")
    check(abs(state.O_T_EE[14] - state.O_T_EE_d[14]) < 1e-3, "O_T_EE at rest")
    refused = False
    try:
        robot.set_load(5.0, [0.0, 0.0, 0.0], [0.0] * 9)
    except franka.CommandException as e:
        refused = "rejected" in str(e).lower()
    check(refused, "a 5 kg load is refused (kInvalidArgumentRejected)")
    robot.set_EE(identity)
    print("ok setters", flush=True)

    # A joint velocity motion: joint 4 by about 0.2 rad/s * 1 s / 2 = 0.1 rad.
    before = motion(robot, lambda: velocity_bump(robot, 3, 0.2, 1.0))
    after = fresh(robot)
    moved = after.q[3] - before[3]
    check(0.08 < moved < 0.12, f"joint 4 moved {moved} rad")
    check(after.robot_mode == franka.RobotMode.Idle, f"idle after: {after.robot_mode}")
    print(f"ok joint velocity motion (joint 4 moved {moved:.4f} rad)", flush=True)

    # A joint position motion: joint 1 by 0.1 rad in 1.5 s.
    start = motion(robot, lambda: position_move(robot, 0, 0.1, 1.5))
    after = fresh(robot)
    moved = after.q[0] - start[0]
    check(abs(moved - 0.1) < 0.01, f"joint 1 moved {moved} rad")
    print(f"ok joint position motion (joint 1 moved {moved:.4f} rad)", flush=True)

    # Torque control, zero command for 1 s: the robot compensates its model's gravity, the
    # declared load's included.
    robot.set_load(load, [0.0, 0.0, 0.0], [0.0] * 9)
    check(abs(fresh(robot).m_load - load) < 1e-6, "m_load in the state")
    states = motion(robot, lambda: torque_run(robot, 1.0, lambda t: [0.0] * 7))
    drift = [states[-1].q[i] - states[0].q[i] for i in range(7)]
    check(max(abs(d) for d in drift) < 0.005, f"zero torque floats: drift {drift}")
    check(all(abs(x) < 1e-6 for s in states[5:] for x in s.tau_J_d), "tau_J_d is the command")
    print("ok zero torque: drift over 1 s " + " ".join(f"{d:+.5f}" for d in drift), flush=True)

    # A torque pulse on joint 1: +2 Nm for 0.3 s, ramped at 100 Nm/s (under 1000 Nm/s).
    def pulse(t):
        tau = [0.0] * 7
        ramp = min(t / 0.02, 1.0, max(0.0, (0.32 - t) / 0.02))
        tau[0] = 2.0 * ramp
        return tau

    states = motion(robot, lambda: torque_run(robot, 0.35, pulse))
    moved = states[-1].q[0] - states[0].q[0]
    check(moved > 0.002, f"a positive pulse on joint 1 moves it positive: {moved}")
    others = max(abs(states[-1].q[i] - states[0].q[i]) for i in range(1, 7))
    check(others < abs(moved), f"the pulse moves joint 1 most: {moved} vs {others}")
    print(f"ok torque pulse (joint 1 moved {moved:+.4f} rad, others at most {others:.4f})",
          flush=True)

    # A torque jump: 10 Nm on joint 1 in one cycle (10000 Nm/s): the robot's reflex.
    raised = None
    try:
        motion(robot, lambda: torque_run(robot, 0.1, lambda t: [10.0 if t > 0.01 else 0.0] + [0.0] * 6))
    except franka.ControlException as e:
        raised = str(e)
    check(raised is not None, "the torque jump raises a ControlException")
    check("controller_torque_discontinuity" in raised, f"named in the exception: {raised}")
    state = fresh(robot)
    check(state.robot_mode == franka.RobotMode.Reflex, f"robot in Reflex: {state.robot_mode}")
    check(state.current_errors.controller_torque_discontinuity, "current_errors has the flag")
    check(state.last_motion_errors.controller_torque_discontinuity, "last_motion_errors too")
    print("ok torque jump refused: controller_torque_discontinuity", flush=True)

    robot.automatic_error_recovery()
    state = fresh(robot)
    check(state.robot_mode == franka.RobotMode.Idle, f"idle after recovery: {state.robot_mode}")
    check(not state.current_errors, f"errors cleared: {state.current_errors}")
    check(state.last_motion_errors.controller_torque_discontinuity, "last motion's errors kept")
    print("ok automatic_error_recovery", flush=True)

    before = motion(robot, lambda: velocity_bump(robot, 3, -0.2, 1.0))
    moved = fresh(robot).q[3] - before[3]
    check(-0.12 < moved < -0.08, f"joint 4 moved back {moved} rad")
    print("ok a motion after the recovery", flush=True)


if __name__ == "__main__":
    main()
