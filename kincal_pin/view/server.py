"""The meshcat server of ``kincal view``: bound to 127.0.0.1, and dying with its parent.

meshcat's own server listens for browsers on every interface (only its ZeroMQ socket is on
127.0.0.1) and, started in a session of its own, outlives a parent killed by SIGKILL. This
module runs the same server (``meshcat.servers.zmqserver``) with both sockets on one host
(127.0.0.1 unless the caller widens it), and ends it when its parent process ends: by the
kernel's parent-death signal on Linux, and by a watchdog thread everywhere.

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

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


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
    tornado.web.Application.listen = functools.partialmethod(listen, address=host)
    bridge = ZMQWebSocketBridge(host=host)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    bridge.run()


def start(host: str = "127.0.0.1"):
    """Start the server; returns (process, zmq_url, web_url)."""
    cmd = [sys.executable, "-u", "-m", "kincal_pin.view.server", "--host", host,
           "--parent", str(os.getpid())]
    errfile = tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=errfile)
    urls = {}
    while len(urls) < 2:
        line = proc.stdout.readline().decode(errors="replace").strip()
        if not line and proc.poll() is not None:
            errfile.seek(0)
            err = errfile.read().decode(errors="replace").strip().splitlines()
            raise RuntimeError("the meshcat server exited: " + (err[-1] if err else "no message"))
        key, sep, value = line.partition("=")
        if sep and key in ("zmq_url", "web_url"):
            urls[key] = value
    # keep reading what it prints, so that a full pipe never blocks it
    threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()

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
