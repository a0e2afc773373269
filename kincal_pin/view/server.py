"""The meshcat server of ``kincal view``: bound to 127.0.0.1, and dying with its parent.

meshcat's own server listens for browsers on every interface (only its ZeroMQ socket is on
127.0.0.1) and, started in a session of its own, outlives a parent killed by SIGKILL. This
module runs the same server (``meshcat.servers.zmqserver``) with both sockets on one host
(127.0.0.1, or another loopback address: ``check_host``), and ends it when its parent
process ends: by the kernel's parent-death signal on Linux, and by a watchdog thread everywhere.

    python -m kincal_pin.view.server --host 127.0.0.1 --parent PID
"""

from __future__ import annotations

import argparse
import atexit
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

LOCAL_HOSTS = ("127.0.0.1", "localhost")


def check_host(host: str, what: str = "host") -> str:
    """``host`` if it is an IPv4 loopback address (127.0.0.0/8) or ``localhost``; else a
    KincalError saying why not. The server serves the scene without authentication, so by
    the project's policy it listens on this machine only; meshcat's ZeroMQ socket does not
    take IPv6 addresses."""
    import ipaddress

    from ..errors import KincalError
    if host == "localhost":
        return host
    try:
        ip = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        ip = None
    if ip is not None and ip.version == 4 and ip.is_loopback:
        return host
    if ip is not None and ip.version == 6 and ip.is_loopback:
        raise KincalError(f"{what} {host!r}: meshcat's server does not listen on IPv6 "
                          "addresses; use 127.0.0.1")
    raise KincalError(f"{what} {host!r}: the viewer listens on a loopback address only "
                      "(127.0.0.1, localhost): it serves the scene to anyone who connects, "
                      "without authentication; to view it from another machine, forward the "
                      "port (ssh -L 7000:127.0.0.1:7000 THIS_MACHINE)")


def _check_bind(host: str) -> None:
    """Bind a socket on ``host`` once, so that an address this machine cannot listen on is
    named with its real cause (meshcat says only "Could not find an available port")."""
    import socket

    from ..errors import KincalError
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind((host, 0))
    except OSError as exc:
        raise KincalError(f"the viewer cannot listen on {host}: "
                          f"{exc.strerror or exc}") from None


def _die_with_parent(parent: int) -> None:
    if sys.platform.startswith("linux"):
        import ctypes
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(0)

    def watch():
        while True:
            if os.getppid() != parent:
                os._exit(0)
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True).start()


def serve(host: str, parent: int) -> None:
    import functools

    import tornado.web
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    _die_with_parent(parent)
    signal.signal(signal.SIGTERM, lambda *_: os._exit(0))
    listen = tornado.web.Application.listen
    # every server the bridge starts listens on host only (setattr: mypy refuses a method
    # assigned, and this patch is deliberate)
    patched = functools.partialmethod(listen, address=host)
    setattr(tornado.web.Application, "listen", patched)  # noqa: B010
    bridge = ZMQWebSocketBridge(host=host)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    bridge.run()


def start(host: str = "127.0.0.1"):
    """Start the server; returns (process, zmq_url, web_url)."""
    from ..errors import KincalError
    check_host(host)
    _check_bind(host)
    cmd = [sys.executable, "-u", "-m", "kincal_pin.view.server", "--host", host,
           "--parent", str(os.getpid())]
    errfile = tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=errfile)
    out = proc.stdout
    assert out is not None  # stdout=PIPE
    urls: dict[str, str] = {}
    while len(urls) < 2:
        line = out.readline().decode(errors="replace").strip()
        if not line and proc.poll() is not None:
            errfile.seek(0)
            err = errfile.read().decode(errors="replace").strip().splitlines()
            raise KincalError(f"the meshcat server (on {host}) exited: "
                              + (err[-1] if err else "no message"))
        key, sep, value = line.partition("=")
        if sep and key in ("zmq_url", "web_url"):
            urls[key] = value
    # keep reading what it prints, so that a full pipe never blocks it
    threading.Thread(target=lambda: [None for _ in out], daemon=True).start()

    def cleanup():
        if proc.poll() is None:
            proc.kill()
            proc.wait()

    atexit.register(cleanup)
    return proc, urls["zmq_url"], urls["web_url"]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--parent", type=int, required=True)
    a = ap.parse_args(argv)
    serve(a.host, a.parent)


if __name__ == "__main__":
    main()
