"""A sawSocketStreamer stand-in that renders force feedback: streams a master pose at 1 kHz to a
ds4d UDP backend on 127.0.0.1, moves the tip along -UP (so the simulated gripper presses onto the
table), presses the clutch, and logs every ``body/servo_cf`` datagram ds4d sends back.

Usage: udp_haptic_master.py PORT UP_X UP_Y UP_Z SCALE
  UP: the world's up as a unit vector in the master base frame (the mapping's B_R_W z column);
  SCALE: the mapping's motion scale. The tip keeps the identity rotation, so a tip-frame wrench is
  also the base-frame wrench.

Timeline (seconds from the first sample): 0-1.5 hold; 1.5-4.5 move the gripper 0.3 m down in the
world; 4.5-5.5 hold there (pressing); then three clutch presses, at 5.5, 6.3 and 7.1 s, each held
0.3 s (each after a 3 ms pause with the socket drained, so whatever arrives next was sent after
the press; the force builds up again between them); 9.5 stop.
Prints one JSON object: every wrench received (t from the first sample, force), each clutch
press's measurements, counts.
"""

import json
import math
import socket
import sys
import time

import trajectory

RATE_HZ = 1000.0
IDENTITY = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
P0 = (0.0, 0.0, 0.0)


def pose_datagram(stamp, position):
    return json.dumps(
        {
            "measured_cp": {
                "AutomaticTimestamp": False,
                "MovingFrame": "MTML",
                "Position": {"Rotation": IDENTITY, "Translation": list(position)},
                "ReferenceFrame": "MTML_base",
                "Timestamp": stamp,
                "Valid": True,
            }
        },
        separators=(",", ":"),
    ).encode()


def gripper_datagram(stamp):
    return json.dumps(
        {
            "gripper/measured_js": {
                "Name": ["gripper"],
                "Position": [0.6],
                "Timestamp": stamp,
                "Valid": True,
            }
        }
    ).encode()


def parse_wrench(data):
    try:
        values = json.loads(data)["body/servo_cf"]["Force"]
    except (ValueError, KeyError, TypeError):
        return None
    # serde_json writes a NaN as null
    return [v if isinstance(v, (int, float)) else float("nan") for v in values]


def main():
    port = int(sys.argv[1])
    up = [float(v) for v in sys.argv[2:5]]
    scale = float(sys.argv[5])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    target = ("127.0.0.1", port)
    wrenches, malformed = [], 0
    t0 = time.perf_counter()

    def drain():
        nonlocal malformed
        while True:
            try:
                data = sock.recv(65536)
            except BlockingIOError:
                return
            w = parse_wrench(data)
            if w is None:
                malformed += 1
            else:
                wrenches.append([time.perf_counter() - t0] + w)

    sock.sendto(b'{"coag":{"Type":"PRESSED"}}', target)
    sock.sendto(b'{"clutch":{"Type":"RELEASED"}}', target)
    clock = trajectory.Clock(time, RATE_HZ)
    presses = {int(t * RATE_HZ): int((t + 0.3) * RATE_HZ) for t in (5.5, 6.3, 7.1)}
    releases = {}
    clutches = []
    depth_master = 0.3 / scale
    n = int(9.5 * RATE_HZ)
    for k in range(n):
        clock.tick()
        t = k / RATE_HZ
        if k in presses:
            clutch = {}
            clutches.append(clutch)
            releases[presses[k]] = clutch
            drain()
            time.sleep(0.003)
            drain()
            clutch["before"] = len(wrenches)
            sent_at = time.perf_counter()
            sock.sendto(b'{"clutch":{"Type":"PRESSED"}}', target)
            clutch["pressed_at"] = sent_at - t0
            # the zero, waited for without sending anything else
            deadline = sent_at + 0.05
            while time.perf_counter() < deadline and len(wrenches) == clutch["before"]:
                drain()
            if len(wrenches) > clutch["before"]:
                clutch["first_after"] = wrenches[clutch["before"]]
                clutch["latency_s"] = wrenches[clutch["before"]][0] - clutch["pressed_at"]
        if k in releases:
            sock.sendto(b'{"clutch":{"Type":"RELEASED"}}', target)
            releases[k]["released_at"] = time.perf_counter() - t0
        s = min(max((t - 1.5) / 3.0, 0.0), 1.0)
        position = [P0[i] - up[i] * depth_master * s for i in range(3)]
        stamp = time.time()
        sock.sendto(pose_datagram(stamp, position), target)
        if k % 10 == 0:
            sock.sendto(gripper_datagram(stamp), target)
        drain()
    time.sleep(0.05)
    drain()
    finite = all(all(math.isfinite(v) for v in w[1:]) for w in wrenches)
    print(
        json.dumps(
            {
                "poses": n,
                "wrenches": wrenches,
                "malformed": malformed,
                "all_finite": finite,
                "clutches": clutches,
            }
        ),
        flush=True,
    )


if __name__ == "__main__":
    main()
