"""The run dashboard drawn by a process of its own, so that drawing never costs the nodes a deadline.

Drawing a frame of the dashboard (rich's layout of tables and braille plots, then the terminal
write) takes milliseconds of Python; in the run's process it would hold the interpreter lock that
the realtime loop needs every millisecond. So the run's thread only copies what the dashboard shows
(:func:`bench.dashboard.collect`, about 1 ms with its pickling on a loaded machine, in the realtime
loop's slack as a measured housekeeping task),
pickles the copy and sends it as one datagram on a Unix socket that never blocks: when the renderer
is behind, the copy is dropped (and counted), never waited for.

The renderer (``python -m bench.dashboard_process``, spawned rather than forked: the run's process
may hold threads and a large heap) owns the terminal while the run lasts: it draws the newest copy
with ``rich.live.Live`` and prints the run's log lines and stray prints above it (the run forwards
them as datagrams, so that they do not tear the display). It ignores SIGINT (Ctrl-C is the run's to
handle; the run then stops it) and exits by itself when the run's process is gone.
"""

from __future__ import annotations

import argparse
import io
import logging
import os
import pickle
import select
import signal
import socket
import subprocess
import sys
import time

log = logging.getLogger(__name__)

READY_WAIT_S = 30.0  #: the renderer's start (imports rich and the bench's renderer: ~1 s, more when loaded)
STOP_WAIT_S = 5.0
MAX_DATAGRAM = 256 << 10  #: the largest snapshot sent (the demo's is about 30 kB); larger ones are dropped
#: what may wait for the renderer: a few snapshots (it draws only the newest); beyond, sends are dropped
SOCKET_BUFFER = 2 * MAX_DATAGRAM
_POLL_S = 0.5  #: how often an idle renderer checks that the run's process is still there


class RendererUnavailable(RuntimeError):
    """The renderer process could not be started (the dashboard then draws in the run's thread)."""


class RenderProcess:
    """The renderer's process and the run's end of the socket (see the module docstring).

    Args:
        stderr: draw on the renderer's stderr (the run's ``--json`` puts its summary on stdout).
        view: "run" (:func:`bench.dashboard.render` of a DashboardData) or "node"
            (:func:`bench.node_dashboard.render_node` of a NodeData).

    Raises:
        RendererUnavailable: the renderer did not start or did not say it was ready in time.
    """

    def __init__(self, stderr: bool = False, view: str = "run"):
        self.sent = self.dropped = 0
        self.cost_max_ns = self.cost_total_ns = 0
        self._encode_ns = 0  #: the cost of the message :meth:`encode` made last, counted in its send's
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        for s in (parent, child):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SOCKET_BUFFER)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SOCKET_BUFFER)
        command = [sys.executable, "-m", "bench.dashboard_process", "--fd", str(child.fileno()),
                   "--parent", str(os.getpid()), "--view", view] + (["--stderr"] if stderr else [])
        sys.stdout.flush()
        sys.stderr.flush()
        try:
            self.proc = subprocess.Popen(command, pass_fds=(child.fileno(),), stdin=subprocess.DEVNULL)
        except OSError as exc:
            parent.close()
            raise RendererUnavailable(f"cannot start the dashboard's renderer: {exc}") from exc
        finally:
            child.close()
        self.sock = parent
        self._wait_ready()
        self.sock.setblocking(False)
        self._saved: list = []

    def _wait_ready(self) -> None:
        self.sock.settimeout(READY_WAIT_S)
        try:
            ready = self.sock.recv(64)
        except (socket.timeout, OSError) as exc:
            ready = repr(exc).encode()
        if ready != b"ready":
            self._end(kill=True)
            raise RendererUnavailable(f"the dashboard's renderer did not start within {READY_WAIT_S:g} s "
                                      f"({ready.decode(errors='replace')}; exit {self.proc.poll()})")

    def redirect_output(self) -> None:
        """Send the run's log lines and prints to the renderer (printed above the display)."""
        stream = _ForwardStream(self)
        self._saved = [(h, h.setStream(stream)) for h in logging.getLogger().handlers
                       if type(h) is logging.StreamHandler and h.stream in (sys.stderr, sys.__stderr__,
                                                                            sys.stdout, sys.__stdout__)]
        self._streams = (sys.stdout, sys.stderr)
        sys.stdout = sys.stderr = stream

    def send(self, kind: str, payload) -> bool:
        """One message to the renderer; False when it was dropped (the renderer is behind or gone)."""
        return self.send_encoded(self.encode(kind, payload))

    def encode(self, kind: str, payload) -> bytes:
        """A message as :meth:`send_encoded` sends it (the two halves of :meth:`send`, for a caller that
        spreads its work over the slack of a realtime loop); its cost is counted in the send's."""
        start = time.monotonic_ns()
        data = pickle.dumps((kind, payload), protocol=pickle.HIGHEST_PROTOCOL)
        self._encode_ns = time.monotonic_ns() - start
        return data

    def send_encoded(self, data: bytes) -> bool:
        """Send a message made by :meth:`encode`; False when it was dropped (too large, the renderer
        behind or gone)."""
        start = time.monotonic_ns() - self._encode_ns
        self._encode_ns = 0
        ok = len(data) <= MAX_DATAGRAM
        if ok:
            try:
                self.sock.send(data)
            except OSError:  # full (the renderer is behind), or the renderer is gone: the run goes on
                ok = False
        cost = time.monotonic_ns() - start
        self.sent += ok
        self.dropped += not ok
        self.cost_total_ns += cost
        self.cost_max_ns = max(self.cost_max_ns, cost)
        return ok

    def close(self) -> None:
        """Stop the renderer (it clears its display), bounded in time; output goes where it went before."""
        for handler, stream in self._saved:
            handler.setStream(stream)
        self._saved = []
        if hasattr(self, "_streams"):
            sys.stdout, sys.stderr = self._streams
            del self._streams
        self.sock.settimeout(STOP_WAIT_S)
        try:
            self.sock.send(pickle.dumps(("stop", None)))
        except OSError:
            pass
        self._end(kill=False)

    def _end(self, kill: bool) -> None:
        if not kill:
            try:
                self.proc.wait(STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                kill = True
        if kill and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.sock.close()

    def summary(self) -> dict:
        """What the hand-over cost the run's thread: snapshots sent and dropped, cost per send."""
        n = self.sent + self.dropped
        return {"sent": self.sent, "dropped": self.dropped,
                "cost_mean_s": self.cost_total_ns / n * 1e-9 if n else None,
                "cost_max_s": self.cost_max_ns * 1e-9 if n else None}


class _ForwardStream(io.TextIOBase):
    """A text stream whose writes go to the renderer (to the real stderr when it cannot take them)."""

    def __init__(self, process: RenderProcess):
        self.process = process

    def write(self, text: str) -> int:
        if text and not self.process.send("text", text):
            sys.__stderr__.write(text)
        return len(text)

    def isatty(self) -> bool:
        return False


# -- the renderer ------------------------------------------------------------------------------
def _drain(sock: socket.socket, console, state: dict) -> tuple[bool, bool]:
    """Take every message queued: text printed, only the newest snapshot kept. (stop, fresh)."""
    fresh = False
    while True:
        try:
            datagram = sock.recv(MAX_DATAGRAM + 1024, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return False, fresh
        if not datagram:  # the run's end of the socket is closed
            return True, fresh
        kind, payload = pickle.loads(datagram)
        if kind == "stop":
            return True, fresh
        if kind == "text":
            state["text"] += payload
            *lines, state["text"] = state["text"].split("\n")
            for line in lines:
                console.print(line, markup=False, highlight=False, soft_wrap=True)
        elif kind == "data":
            state["data"], fresh = payload, True


VIEWS = ("run", "node")


def _renderer(view: str):
    """The pure render function of a view: ``render(snapshot or None, width)``."""
    if view == "node":
        from bench.node_dashboard import render_node

        return render_node
    from bench.dashboard import render

    return render


def _parent_gone(parent: int) -> bool:
    try:
        os.kill(parent, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return os.getppid() != parent


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the run's; the run then tells us to stop
    parser = argparse.ArgumentParser(prog="python -m bench.dashboard_process")
    parser.add_argument("--fd", type=int, required=True, help="the renderer's end of the datagram socket")
    parser.add_argument("--parent", type=int, required=True, help="the run's process id")
    parser.add_argument("--stderr", action="store_true", help="draw on stderr")
    parser.add_argument("--view", choices=VIEWS, default="run", help="what the snapshots are")
    args = parser.parse_args(argv)
    sock = socket.socket(fileno=args.fd)
    from rich.console import Console
    from rich.live import Live

    render = _renderer(args.view)
    console = Console(stderr=args.stderr)
    state = {"data": None, "text": ""}

    class View:
        def __rich__(self):
            return render(state["data"], console.width)

    sock.send(b"ready")
    sock.setblocking(False)
    with Live(View(), console=console, auto_refresh=False, transient=True, vertical_overflow="crop") as live:
        while True:
            readable, _, _ = select.select([sock], [], [], _POLL_S)
            if not readable:
                if _parent_gone(args.parent):
                    return 1
                continue
            stop, fresh = _drain(sock, live.console, state)
            if fresh:
                live.refresh()
            if stop:
                break
    if state["text"]:
        console.print(state["text"], markup=False, highlight=False, soft_wrap=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
