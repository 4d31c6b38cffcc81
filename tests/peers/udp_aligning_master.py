"""A sawSocketStreamer stand-in for an MTM that obeys ``move_cp``: streams its tip pose at 1 kHz
to a ds4d UDP backend on 127.0.0.1; a ``move_cp`` goal turns its wrist toward the goal's
orientation at 2 rad/s (the console's trajectory; the position stays), a ``body/servo_cf``
frees the wrist again (effort mode, as the dVRK's teleop does on following).

Usage: udp_aligning_master.py PORT DURATION_S R00 R01 ... R22  (the start rotation, rows)
Prints one JSON object: moves and wrenches received, when, and the angle left to the goal.
"""

import json
import math
import socket
import sys
import time

import trajectory

RATE_HZ = 1000.0
SLEW_RAD_PER_S = 2.0


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


def log_so3(r):
    """Rotation vector of r."""
    c = max(-1.0, min(1.0, (r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0))
    angle = math.acos(c)
    if angle < 1e-9:
        return [0.0, 0.0, 0.0]
    if angle > math.pi - 1e-6:
        # near a half turn: the axis from the diagonal
        axis = [math.sqrt(max(0.0, (r[i][i] + 1.0) / 2.0)) for i in range(3)]
        k = max(range(3), key=lambda i: axis[i])
        for i in range(3):
            if i != k and r[k][i] < 0:
                axis[i] = -axis[i]
        return [angle * a for a in axis]
    s = 2.0 * math.sin(angle)
    axis = [(r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s]
    return [angle * a for a in axis]


def exp_so3(v):
    angle = math.sqrt(sum(x * x for x in v))
    if angle < 1e-12:
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    x, y, z = (c / angle for c in v)
    c, s, t = math.cos(angle), math.sin(angle), 1.0 - math.cos(angle)
    return [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]


def main():
    port, duration_s = int(sys.argv[1]), float(sys.argv[2])
    values = [float(v) for v in sys.argv[3:12]]
    rotation = [values[0:3], values[3:6], values[6:9]]
    position = [0.0, 0.0, 0.0]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    target = ("127.0.0.1", port)
    goal, free = None, True
    log = {
        "moves": 0,
        "first_move_at": None,
        "wrenches": 0,
        "released_at": None,
        "malformed": 0,
        "angle_left_rad": None,
    }
    t0 = time.perf_counter()
    sock.sendto(b'{"coag":{"Type":"PRESSED"}}', target)
    sock.sendto(b'{"clutch":{"Type":"RELEASED"}}', target)
    clock = trajectory.Clock(time, RATE_HZ)
    for _ in range(int(duration_s * RATE_HZ)):
        clock.tick()
        now = time.perf_counter() - t0
        while True:
            try:
                message = json.loads(sock.recv(65536))
            except BlockingIOError:
                break
            except ValueError:
                log["malformed"] += 1
                continue
            if "move_cp" in message:
                goal = message["move_cp"]["Goal"]["Rotation"]
                free = False
                log["moves"] += 1
                if log["first_move_at"] is None:
                    log["first_move_at"] = now
            elif "body/servo_cf" in message:
                log["wrenches"] += 1
                if not free:
                    free = True
                    log["released_at"] = now
            else:
                log["malformed"] += 1
        if goal is not None and not free:
            left = log_so3(matmul(transpose(rotation), goal))
            angle = math.sqrt(sum(x * x for x in left))
            step = min(angle, SLEW_RAD_PER_S / RATE_HZ)
            if angle > 1e-12:
                rotation = matmul(rotation, exp_so3([x * step / angle for x in left]))
        stamp = time.time()
        sock.sendto(
            json.dumps(
                {
                    "measured_cp": {
                        "AutomaticTimestamp": False,
                        "MovingFrame": "MTML",
                        "Position": {"Rotation": rotation, "Translation": position},
                        "ReferenceFrame": "MTML_base",
                        "Timestamp": stamp,
                        "Valid": True,
                    }
                },
                separators=(",", ":"),
            ).encode(),
            target,
        )
    if goal is not None:
        left = log_so3(matmul(transpose(rotation), goal))
        log["angle_left_rad"] = math.sqrt(sum(x * x for x in left))
    print(json.dumps(log), flush=True)


if __name__ == "__main__":
    main()
