"""`--rerun-serve`: a logger process serves its live recording in Rerun's web viewer and says where."""

import os
import re
import subprocess
import sys
import threading
import urllib.parse
import urllib.request

from tests.integration.conftest import free_port, stop_process


def test_logger_serves_the_web_viewer_and_prints_its_address(router, tmp_path):
    _, endpoint = router
    web, grpc = free_port(), free_port()
    proc = subprocess.Popen([sys.executable, "-m", "services.logger", "--connect", endpoint, "--output-dir", str(tmp_path),
                             "--no-rrd", "--rerun-serve", "--rerun-web-port", str(web), "--rerun-grpc-port", str(grpc)],
                            cwd=tmp_path, stderr=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: list[str] = []
    found = threading.Event()

    def drain():
        for line in proc.stderr:
            lines.append(line)
            if "rerun: open " in line:
                found.set()

    t = threading.Thread(target=drain, daemon=True)
    t.start()
    try:
        assert found.wait(90), "".join(lines)
        url = re.search(r"rerun: open (\S+)", "".join(lines)).group(1)
        parts = urllib.parse.urlsplit(url)
        assert parts.netloc == f"127.0.0.1:{web}"
        stream = urllib.parse.parse_qs(parts.query)["url"][0]
        assert stream == f"rerun+http://127.0.0.1:{grpc}/proxy"
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=30) as page:
            body = page.read().decode("utf-8", "replace")
        assert page.status == 200 and "re_viewer" in body  # the viewer's page, which loads its wasm
    finally:
        rc = stop_process(proc)
        t.join(10)
    assert rc == 0, "".join(lines)
