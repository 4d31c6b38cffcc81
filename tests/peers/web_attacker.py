"""A hostile and a careless client of ds4d's web input (tests/teleop_web_refusals.rs).

Against `https://127.0.0.1:PORT/?token=T` (the server's certificate trusted from its PEM file):
requests without the token, with a wrong one, with another Host and another Origin; a second
client while one controls; then on the controlling connection malformed, binary, NaN,
non-unit-quaternion and jumping samples between good ones, a flood, and an oversized message
(the server closes that connection); then a new client, served as before. A refused request's
connection must be closed by the server after its answer. Every good sample is
the same pose with the move button held, so the robot's goal must never move. Prints one JSON
summary of what it sent and what it was answered.

Usage: web_attacker.py URL CERT_PEM
"""

import faulthandler
import http.client
import json
import socket
import ssl
import sys
import time
import urllib.parse

from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

POSITION = [0.05, 1.2, -0.3]


def sample(seq, position=None, quaternion=None):
    return json.dumps(
        {
            "type": "pose",
            "seq": seq,
            "t_ms": time.time() * 1e3,
            "p": POSITION if position is None else position,
            "q": [0.0, 0.0, 0.0, 1.0] if quaternion is None else quaternion,
            "trigger": 0.0,
            "move": True,
        }
    )


def http_status(host, port, context, path, host_header=None):
    connection = http.client.HTTPSConnection(host, port, context=context, timeout=5)
    headers = {} if host_header is None else {"Host": host_header}
    connection.request("GET", path, headers=headers)
    response = connection.getresponse()
    body = response.read()
    connection.close()
    return response.status, dict(response.getheaders()), body


def refusal_closes(host, port, context, request):
    """Sends one raw HTTP/1.1 `request` over TLS and reads to the end: the answer's status, and
    whether the server closed the connection after it (within 5 s)."""
    answer = b""
    with socket.create_connection((host, port), timeout=5) as tcp:
        with context.wrap_socket(tcp, server_hostname=host) as tls:
            tls.sendall(request)
            try:
                while chunk := tls.recv(65536):
                    answer += chunk
                closed = True
            except TimeoutError:
                closed = False
    status = int(answer.split(b" ", 2)[1]) if answer else None
    return {"status": status, "closed": closed}


def ws_status(uri, context, origin):
    """The HTTP status a WebSocket handshake is refused with (101 if it is accepted)."""
    try:
        with connect(uri, ssl=context, origin=origin, open_timeout=5):
            return 101
    except InvalidStatus as refused:
        return refused.response.status_code


def main():
    url, cert = sys.argv[1], sys.argv[2]
    parts = urllib.parse.urlsplit(url)
    token = urllib.parse.parse_qs(parts.query)["token"][0]
    host, port = parts.hostname, parts.port
    origin = f"https://{parts.netloc}"
    ws = f"wss://{parts.netloc}/ws?token={token}"
    context = ssl.create_default_context(cafile=cert)
    out = {"http": {}, "ws": {}}

    # the page: no token, a wrong one, another Host (DNS rebinding), then the real one
    out["http"]["no_token"] = http_status(host, port, context, "/")[0]
    out["http"]["wrong_token"] = http_status(host, port, context, "/?token=" + "0" * 32)[0]
    out["http"]["other_host"] = http_status(
        host, port, context, f"/?token={token}", host_header=f"evil.example:{port}"
    )[0]
    status, headers, body = http_status(host, port, context, f"/?token={token}")
    out["http"]["page"] = status
    out["http"]["page_csp"] = headers.get("content-security-policy", "")
    out["http"]["page_has_websocket"] = b"WebSocket" in body
    out["http"]["unknown_path"] = http_status(host, port, context, f"/etc/passwd?token={token}")[0]

    # the WebSocket: no token, another Origin
    out["ws"]["no_token"] = ws_status(f"wss://{parts.netloc}/ws", context, origin)
    out["ws"]["other_origin"] = ws_status(ws, context, "https://evil.example")
    # a refused request's connection ends with its answer (no keep-alive for a refused client)
    host_header = f"Host: {parts.netloc}\r\n"
    upgrade = (
        "GET /ws HTTP/1.1\r\n" + host_header + f"Origin: {origin}\r\n"
        "Upgrade: websocket\r\nConnection: Upgrade\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )
    out["ws"]["refused_closes"] = refusal_closes(host, port, context, upgrade.encode())
    # the page without a token, and the answers no handler writes: an unknown path, a query
    # that does not parse
    for name, target in [
        ("refused_closes", "/"),
        ("not_found_closes", f"/nowhere?token={token}"),
        ("bad_query_closes", f"/?token={token}&token={token}"),
    ]:
        out["http"][name] = refusal_closes(
            host, port, context, f"GET {target} HTTP/1.1\r\n{host_header}\r\n".encode()
        )

    good = 0
    seq = 0

    def send_good(socket, n, rate_hz=100.0):
        nonlocal good, seq
        for _ in range(n):
            seq += 1
            socket.send(sample(seq))
            good += 1
            time.sleep(1.0 / rate_hz)

    with connect(ws, ssl=context, origin=origin, max_size=2**20) as controlling:
        controlling.send(json.dumps({"type": "hello", "device": "vr", "mode": "immersive-vr"}))
        send_good(controlling, 100)
        # a second device while this one controls
        out["ws"]["second_client"] = ws_status(ws, context, origin)
        bad = [
            "{",
            json.dumps({"type": "pose"}),
            json.dumps({"type": "exec", "cmd": "touch /tmp/ds4d-web-pwned", "file": "/etc/passwd"}),
        ]
        for text in bad:
            controlling.send(text)
            send_good(controlling, 5)
        controlling.send(b"\x00\x01binary")
        send_good(controlling, 5)
        for _ in range(2):
            seq += 1
            # JSON's NaN: null
            controlling.send(sample(seq, position=[None, 1.2, -0.3]))
            send_good(controlling, 5)
        seq += 1
        controlling.send(sample(seq, quaternion=[0.0, 0.0, 0.0, 2.0]))
        send_good(controlling, 5)
        seq += 1
        controlling.send(sample(seq, position=[POSITION[0] + 1.0, POSITION[1], POSITION[2]]))
        send_good(controlling, 5)
        # a flood: as fast as the socket takes it
        flood = 3000
        started = time.monotonic()
        for _ in range(flood):
            seq += 1
            controlling.send(sample(seq))
        out["flood"] = {"sent": flood, "seconds": time.monotonic() - started}
        time.sleep(0.5)
        send_good(controlling, 50)
        # more than max_message_bytes: the server closes this connection
        controlling.send(json.dumps({"type": "pose", "pad": "x" * 4000}))
        try:
            controlling.recv(timeout=5)
            while True:
                controlling.recv(timeout=5)
        except ConnectionClosed as closed:
            out["ws"]["oversized_close_code"] = closed.rcvd.code if closed.rcvd else None
        except TimeoutError:
            out["ws"]["oversized_close_code"] = "not closed"
    out["bad"] = {"malformed": len(bad), "binary": 1, "non_finite": 2, "not_unit": 1, "jump": 1}

    # the server keeps serving: a new client controls
    time.sleep(0.3)
    with connect(ws, ssl=context, origin=origin) as again:
        again.send(json.dumps({"type": "hello", "device": "vr", "mode": "immersive-vr"}))
        send_good(again, 50)
        status = json.loads(again.recv(timeout=5))
        out["ws"]["status_after"] = status
        again.send(json.dumps({"type": "end"}))
        time.sleep(0.2)
    out["good"] = good
    print(json.dumps(out))


if __name__ == "__main__":
    # a stalled connection prints every thread's stack and exits before the test's 60 s deadline
    # kills this process without them (how the race with the server's TLS 1.3 session tickets,
    # now not sent, was found: src/teleop/web/tls.rs)
    faulthandler.dump_traceback_later(45, exit=True)
    main()
