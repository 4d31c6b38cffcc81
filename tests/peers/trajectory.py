"""The scripted master trajectory the peer tests stream; tests/support/mod.rs computes the same.

u = stamp mod 1000 (s). Position in the MTM base frame (m), a rotation about z (rad) and the
gripper angle (rad) are smooth functions of u, so the receiver can recompute each sample from
its stamp alone.
"""

import math


def position_m(u):
    return (
        0.10 + 0.05 * math.sin(2 * math.pi * 0.5 * u),
        -0.05 + 0.03 * math.sin(2 * math.pi * 0.3 * u + 1.0),
        0.20 + 0.02 * math.sin(2 * math.pi * 0.7 * u),
    )


def yaw_rad(u):
    return 0.2 * math.sin(2 * math.pi * 0.2 * u)


def quaternion_xyzw(u):
    a = yaw_rad(u)
    return (0.0, 0.0, math.sin(a / 2), math.cos(a / 2))


def rotation_rows(u):
    a = yaw_rad(u)
    c, s = math.cos(a), math.sin(a)
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]


def gripper_rad(u):
    return 0.5 + 0.4 * math.sin(2 * math.pi * 0.25 * u)


class Clock:
    """Wall-clock stamps at a fixed rate, busy-waiting for each tick (Python's sleep is coarse)."""

    def __init__(self, import_time, rate_hz):
        self.time = import_time
        self.period = 1.0 / rate_hz
        self.next = import_time.perf_counter()

    def tick(self):
        self.next += self.period
        while True:
            left = self.next - self.time.perf_counter()
            if left <= 0:
                return
            if left > 0.0015:
                self.time.sleep(left - 0.001)
