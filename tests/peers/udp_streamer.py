"""A sawSocketStreamer stand-in: streams an MTM's measured_cp, gripper/measured_js and pedal
events as JSON datagrams to a ds4d UDP backend on 127.0.0.1, plus a known number of bad ones.

Usage: udp_streamer.py PORT RATE_HZ DURATION_S  (prints a JSON summary of what it sent)
"""

import json
import socket
import sys
import time

import trajectory


def pose_datagram(stamp, rotation=None, translation=None, valid=True):
    u = stamp % 1000.0
    return json.dumps(
        {
            "measured_cp": {
                "AutomaticTimestamp": False,
                "MovingFrame": "MTML",
                "Position": {
                    "Rotation": rotation or trajectory.rotation_rows(u),
                    "Translation": translation or list(trajectory.position_m(u)),
                },
                "ReferenceFrame": "MTML_base",
                "Timestamp": stamp,
                "Valid": valid,
            }
        },
        separators=(",", ":"),
    ).encode()


def main():
    port, rate_hz, duration_s = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target = ("127.0.0.1", port)
    sent = {
        "poses": 0,
        "grippers": 0,
        "malformed": 0,
        "non_finite": 0,
        "not_orthonormal": 0,
        "invalid": 0,
        "jump": 0,
    }
    sock.sendto(b'{"coag":{"Type":"PRESSED"}}', target)
    sock.sendto(b'{"clutch":{"Type":"RELEASED"}}', target)
    clock = trajectory.Clock(time, rate_hz)
    n = int(rate_hz * duration_s)
    for k in range(n):
        clock.tick()
        stamp = time.time()
        sock.sendto(pose_datagram(stamp), target)
        sent["poses"] += 1
        if k % 10 == 0:
            js = {
                "gripper/measured_js": {
                    "Name": ["gripper"],
                    "Position": [trajectory.gripper_rad(stamp % 1000.0)],
                    "Timestamp": stamp,
                    "Valid": True,
                }
            }
            sock.sendto(json.dumps(js).encode(), target)
            sent["grippers"] += 1
        # every 100th tick, one bad datagram of each kind, between two good poses
        if k % 100 == 50:
            u = stamp % 1000.0
            sock.sendto(b'{"measured_cp": {"Position": ', target)
            sent["malformed"] += 1
            bad = list(trajectory.position_m(u))
            bad[1] = "NaN"
            sock.sendto(pose_datagram(stamp, translation=bad), target)
            sent["non_finite"] += 1
            rows = trajectory.rotation_rows(u)
            rows[0] = [1.2, 0.0, 0.0]
            sock.sendto(pose_datagram(stamp, rotation=rows), target)
            sent["not_orthonormal"] += 1
            sock.sendto(pose_datagram(stamp, valid=False), target)
            sent["invalid"] += 1
            far = list(trajectory.position_m(u))
            far[0] += 0.5
            sock.sendto(pose_datagram(stamp, translation=far), target)
            sent["jump"] += 1
    print(json.dumps(sent), flush=True)


if __name__ == "__main__":
    main()
