"""`mail serve --protocol groot` against hostile clients on loopback (issue 22): multi-frame
requests, garbage TCP, oversized frames and `kill` leave it serving the next client, and
end it only where `kill` is enabled."""

import os
import socket
import struct
import sys
import time

import msgpack
import pytest
import zmq

from mail_probe import ProbePolicy, spawned, stream_until_refused
from mail_sdk.serving import message_limit, serve

PING = msgpack.packb({"endpoint": "ping"})
KILL = msgpack.packb({"endpoint": "kill"})


def request(port: int, *frames: bytes, timeout_s: float = 5.0):
    """Send one (multi-frame) request from a fresh REQ socket; the decoded reply or None."""
    ctx = zmq.Context()
    sock = ctx.socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(f"tcp://127.0.0.1:{port}")
    try:
        sock.send_multipart(list(frames))
        return msgpack.unpackb(sock.recv()) if sock.poll(int(timeout_s * 1e3)) else None
    finally:
        sock.close()
        ctx.term()


def serving(port: int) -> bool:
    return request(port, PING) == {"status": "ok", "message": "Server is running"}


@pytest.fixture
def server():
    s = serve(ProbePolicy(), "groot", port=0).start()
    yield s
    s.close()


def test_a_two_frame_request_gets_an_error_and_serving_goes_on(server):
    port = server.address[1]
    reply = request(port, PING, PING)
    assert reply == {"error": "ValueError: a GR00T request is one frame, got 2"}
    assert serving(port)
    assert request(port, b"\xc1 not msgpack")["error"].startswith("CodecError: not a msgpack")
    assert serving(port)


def test_garbage_tcp_connections_do_not_stop_the_server(server):
    port = server.address[1]
    garbage = [os.urandom(64), b"\xff" + bytes(8) + b"\x7f\x03\x00NULL" + bytes(48),  # ZMTP 3
               b"\x01\x00" * 40, b"GET / HTTP/1.1\r\n\r\n", bytes(2000)]
    for i in range(10):  # every 0.1 s, each followed by a real client's request
        with socket.create_connection(("127.0.0.1", port), timeout=2) as s:
            s.sendall(garbage[i % len(garbage)])
        time.sleep(0.1)
        assert serving(port), f"after garbage connection {i}"


def zmtp_req(port: int) -> socket.socket:
    """A raw ZMTP 3.0 REQ peer (NULL mechanism) that has done its handshake."""
    s = socket.create_connection(("127.0.0.1", port), timeout=5)
    s.sendall(b"\xff" + bytes(8) + b"\x7f\x03\x00" + b"NULL".ljust(20, b"\0") + b"\0" + bytes(31))
    body = b"\x05READY\x0bSocket-Type" + struct.pack(">I", 3) + b"REQ"
    s.sendall(b"\x04" + bytes([len(body)]) + body)
    greeting = b""
    while len(greeting) < 64:  # the server's greeting: the handshake is under way
        greeting += s.recv(64 - len(greeting))
    s.sendall(b"\x01\x00")  # REQ's empty delimiter frame
    return s


def test_a_frame_declaring_500_mb_is_refused_from_its_header():
    limited = serve(ProbePolicy(), "groot", port=0).start()
    unlimited = serve(ProbePolicy(), "groot", port=0, max_message_bytes=1 << 40).start()
    try:
        assert limited.max_message_bytes == message_limit(ProbePolicy().spec) < 2 << 20
        header = b"\x02" + struct.pack(">Q", 500_000_000)  # a long, final frame
        with zmtp_req(limited.address[1]) as s:
            refused = stream_until_refused(s, header)
        with zmtp_req(unlimited.address[1]) as s:
            read = stream_until_refused(s, header)
        assert refused[1] and refused[0] < 8 << 20, refused
        assert not read[1] and read[0] > refused[0], read
        assert serving(limited.address[1])
    finally:
        limited.close()
        unlimited.close()


def test_kill_is_refused_unless_enabled(server):
    port = server.address[1]
    assert "kill is disabled" in request(port, KILL)["error"]
    assert serving(port)
    guarded = serve(ProbePolicy(), "groot", port=0, api_token="s3cret").start()
    try:
        token = msgpack.packb({"endpoint": "kill", "api_token": "s3cret"})
        assert request(guarded.address[1], KILL)["error"].startswith("Unauthorized")
        assert request(guarded.address[1], token) == {"status": "ok",
                                                      "message": "Server is stopping"}
        guarded._thread.join(5)
        assert not guarded._thread.is_alive()
    finally:
        guarded.close()


@pytest.mark.parametrize("enabled", [True, False])
def test_mail_serve_kill_exits_the_process_and_releases_the_port(enabled):
    argv = [sys.executable, "-m", "mail_sdk.cli", "serve", "toy-servo", "--protocol", "groot",
            "--port", "0"] + (["--option", "allow_kill=true"] if enabled else [])
    with spawned(argv) as (proc, port):
        reply = request(port, KILL)
        if not enabled:
            assert "kill is disabled" in reply["error"] and serving(port)
            assert proc.poll() is None
            return
        assert reply == {"status": "ok", "message": "Server is stopping"}
        assert proc.wait(timeout=10) == 0
        assert "stopped (kill request)" in proc.stdout.read()
        with socket.socket() as s:  # nothing listens on the port any more
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", port))
            s.listen()


def test_a_dead_serving_loop_ends_mail_serve_with_status_1(monkeypatch, capsys):
    """Not a client's doing (those get error replies), but should the loop itself die,
    `mail serve` must not live on holding the port: it exits 1 naming the cause."""
    import argparse

    from mail_groot.server import GrootServer
    from mail_sdk.cli import serve as cli_serve

    def dies(self, zmq):
        raise RuntimeError("the loop broke")

    monkeypatch.setattr(GrootServer, "_loop", dies)
    args = argparse.Namespace(policy="toy-servo", protocol="groot", host="127.0.0.1", port=0,
                              config=None, sessions=1, max_batch=1, max_wait_ms=5.0,
                              option=[])
    assert cli_serve.run(args) == 1
    assert "the serving loop died: RuntimeError: the loop broke" in capsys.readouterr().err


def test_weights_from_config_or_from_mail_serve(monkeypatch):
    from mail_groot.client import GrootPolicy

    policy = ProbePolicy()
    monkeypatch.setattr(policy, "spec", policy.spec.model_copy(update={"weights": "sha256:p"}))
    server = serve(policy, "groot", port=0).start()
    try:
        port = server.address[1]
        with GrootPolicy(port=port, connect_timeout_s=5) as g:
            assert g.spec.weights == "sha256:p"  # from the server's declaration
        with pytest.raises(ValueError, match="serves weights 'sha256:p'.*'sha256:q'"):
            GrootPolicy(port=port, weights="sha256:q", connect_timeout_s=5)
    finally:
        server.close()
