"""``valet view FILE.rrd``: a Rerun recording in; Rerun's web viewer and the file over HTTP out.

    valet view FILE.rrd [--port 9090] [--host 127.0.0.1]

Two servers in this process: Rerun's own web viewer (the wasm app, ``rr.serve_web_viewer``) on
``--port``, and a small file server for the one ``.rrd`` on a free port. The viewer opens the file
by URL (``http://HOST:PORT/?url=<file url>``); the file server sends
``Access-Control-Allow-Origin: *`` because the viewer's page and the file differ in port, hence in
origin. The file server counts what it sent (:class:`FileStats`), which is how a test knows that
the page fetched the whole recording and when the last byte went out.
"""

from __future__ import annotations

import http.server
import logging
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote, urlsplit

import rerun as rr
import tyro

log = logging.getLogger("valet.view")

DEFAULT_WEB_PORT = 9090

# rr.serve_web_viewer cannot be stopped (it lives as long as the process) and refuses a port
# that it already serves; a second recording in the same process reuses the running viewer.
_viewers: set[int] = set()
_viewers_lock = threading.Lock()


class ViewError(Exception):
    """A recording that cannot be served (missing, not an .rrd, a port in use): one line for the user."""


@dataclass
class FileStats:
    """What the file server sent; times are ``time.monotonic()`` seconds (comparable within this process)."""

    size: int
    """Bytes in the file when it was served."""
    requests: int = 0
    """GET requests for the file."""
    bytes_sent: int = 0
    """Body bytes written over every request."""
    first_request_at: float | None = None
    """When the first GET for the file arrived."""
    complete_at: float | None = None
    """When the last byte of the first request that sent the whole file went out."""
    paths: list[str] = field(default_factory=list)
    """Every path asked for, in order (the file's and anything else, answered 404)."""

    @property
    def complete(self) -> bool:
        """One request received the whole file."""
        return self.complete_at is not None


class _FileServer(http.server.ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, address: tuple[str, int], path: Path):
        self.path = path
        self.route = "/" + quote(path.name)
        self.stats = FileStats(size=path.stat().st_size)
        self.lock = threading.Lock()
        super().__init__(address, _FileHandler)


class _FileHandler(http.server.SimpleHTTPRequestHandler):
    """Serves the one file at ``/<name>`` with CORS headers; counts the bytes it sends."""

    server: _FileServer

    def translate_path(self, path: str) -> str:
        return str(self.server.path)

    def send_head(self):
        if urlsplit(self.path).path != self.server.route:  # only the one file: no directory listing
            self.send_error(404, "not served")
            return None
        return super().send_head()

    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        self.send_header("Cache-Control", "no-store")  # a re-recorded file of the same name is fetched again
        super().end_headers()

    def do_OPTIONS(self) -> None:  # a CORS preflight, should the viewer send one
        self.send_response(204)
        self.send_header("Access-Control-Allow-Methods", "GET, HEAD, OPTIONS")
        self.send_header("Access-Control-Allow-Headers", "*")
        self.end_headers()

    def do_GET(self) -> None:
        st = self.server.stats
        with self.server.lock:
            st.paths.append(self.path)
            if urlsplit(self.path).path == self.server.route:
                st.requests += 1
                if st.first_request_at is None:
                    st.first_request_at = time.monotonic()
        super().do_GET()

    def copyfile(self, source, outputfile) -> None:
        sent = 0
        while chunk := source.read(1 << 16):
            outputfile.write(chunk)
            sent += len(chunk)
            with self.server.lock:
                self.server.stats.bytes_sent += len(chunk)
        outputfile.flush()
        with self.server.lock:
            st = self.server.stats
            if sent >= st.size and st.complete_at is None:
                st.complete_at = time.monotonic()

    def log_message(self, format: str, *args) -> None:  # noqa: A002 (the base's name)
        log.debug("%s %s", self.address_string(), format % args)


@dataclass
class ViewServer:
    """A recording served with Rerun's web viewer; ``url`` opens it, ``close()`` stops the file server."""

    url: str
    """Viewer URL that opens the recording (``http://HOST:WEB_PORT/?url=<file_url>``)."""
    file_url: str
    """Where the file server serves the recording."""
    web_port: int
    file_port: int
    _server: _FileServer
    _thread: threading.Thread

    @property
    def stats(self) -> FileStats:
        """What the file server has sent so far."""
        return self._server.stats

    def close(self) -> None:
        """Stop the file server; the viewer itself lives as long as the process (Rerun 0.41 cannot stop it)."""
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5.0)

    def __enter__(self) -> ViewServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _url_host(host: str) -> str:
    """The host to put in a URL: a wildcard bind address is reached on loopback."""
    return "127.0.0.1" if host in ("0.0.0.0", "", "::") else host


def serve_recording(path: str | Path, *, host: str = "127.0.0.1", web_port: int = DEFAULT_WEB_PORT, file_port: int = 0) -> ViewServer:
    """Serve ``path`` (a Rerun ``.rrd``) and Rerun's web viewer; raises :class:`ViewError` with one line.

    ``host`` is the file server's bind address and the host in the URLs; Rerun's viewer server
    binds every interface (0.41 has no option for it). ``file_port`` 0 picks a free port.
    """
    path = Path(path)
    if not path.is_file():
        raise ViewError(f"no such file: {path}")
    if path.suffix != ".rrd":
        raise ViewError(f"not a Rerun recording (.rrd): {path}")
    try:
        server = _FileServer((host, file_port), path.resolve())
    except OSError as exc:
        raise ViewError(f"cannot serve the file on {host}:{file_port}: {exc.strerror or exc}") from None
    try:
        with _viewers_lock:
            if web_port not in _viewers:
                rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=None)
                _viewers.add(web_port)
    except RuntimeError as exc:  # "Failed to create server: Address already in use (os error 98) ..."
        server.server_close()
        reason = "in use" if "in use" in str(exc) else str(exc)
        raise ViewError(f"cannot serve the web viewer on port {web_port}: {reason}") from None
    thread = threading.Thread(target=server.serve_forever, name="rrd-file-server", daemon=True)
    thread.start()
    file_port = server.server_address[1]
    url_host = _url_host(host)
    file_url = f"http://{url_host}:{file_port}{server.route}"
    url = f"http://{url_host}:{web_port}/?url={quote(file_url, safe='')}"
    return ViewServer(url=url, file_url=file_url, web_port=web_port, file_port=file_port, _server=server, _thread=thread)


@dataclass(frozen=True)
class ViewArgs:
    """Open a Rerun recording in Rerun's web viewer, served from this process until Ctrl-C."""

    file: tyro.conf.Positional[Path]
    """The recording (.rrd)."""
    port: int = DEFAULT_WEB_PORT
    """Port of the web viewer (the file gets a free port of its own)."""
    host: str = "127.0.0.1"
    """Address the file server binds and the URLs name (0.0.0.0: reachable from other hosts)."""


def view_main(argv: list[str]) -> int:
    """``valet view FILE.rrd [--port P] [--host H]``"""
    args = tyro.cli(ViewArgs, args=argv, prog="valet view", config=(tyro.conf.OmitArgPrefixes,))
    try:
        view = serve_recording(args.file, host=args.host, web_port=args.port)
    except ViewError as exc:
        print(f"valet view: {exc}", file=sys.stderr)
        return 2
    print(f"valet view: open {view.url}", flush=True)
    print("valet view: serving until Ctrl-C", file=sys.stderr, flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        view.close()
    return 0
