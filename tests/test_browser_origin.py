"""What a browser may do to the trainer, in Debian's chromium (Playwright, no downloaded browser).

A page served from another loopback port (any site the trainer visits could do the same) tries to
fly the drone over ``/ws/control`` with take-over held, a ``no-cors`` ``text/plain`` POST that
starts a new run, and a form POST that pauses the sim: nothing of it may reach the sim or the
store (``app/security.py``'s Origin check).
"""

from __future__ import annotations

import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from app.serverproc import Server, free_port

CHROMIUM = "/usr/bin/chromium"  # Debian's package, as in tests/test_browser.py
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]  # fmt: skip

ATTACK = """<!doctype html><meta charset="utf-8"><title>a page on another port</title>
<form id="f" method="post" action="http://127.0.0.1:{port}/api/sim/pause" target="sink"></form>
<iframe name="sink"></iframe>
<script>
window.attack = {{ws: "connecting", sent: 0, post: "pending", done: false}};
const ws = new WebSocket("ws://127.0.0.1:{port}/ws/control");
ws.onopen = () => {{
  attack.ws = "open";
  let seq = 1;
  setInterval(() => {{
    ws.send(JSON.stringify({{type: "input", seq: seq++, axes: [0, 0, 0, -1], takeover: true,
                             source: "keyboard", age_ms: 0}}));
    attack.sent += 1;
  }}, 30);
}};
ws.onclose = (e) => {{ attack.ws = attack.ws === "open" ? "open, then closed" : "refused " + e.code; }};
fetch("http://127.0.0.1:{port}/api/sim/new-run", {{method: "POST", mode: "no-cors",
      headers: {{"Content-Type": "text/plain"}}, body: JSON.stringify({{name: "pwned"}})}})
  .then(() => {{ attack.post = "sent"; }}, (e) => {{ attack.post = "failed " + e; }});
document.getElementById("f").submit();
setTimeout(() => {{ attack.done = true; }}, 3000);
</script>"""

@pytest.fixture
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def attacker_page_server():
    """A plain HTTP server on another loopback port; ``serve(html)`` sets what it answers."""
    page = {"html": ""}

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self):
            body = page["html"].encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    httpd = ThreadingHTTPServer(("127.0.0.1", free_port()), Handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield page, f"http://127.0.0.1:{httpd.server_address[1]}/"
    httpd.shutdown()
    httpd.server_close()


def test_a_page_on_another_loopback_port_can_neither_fly_nor_command(tmp_path, browser, attacker_page_server):
    srv = Server(tmp_path, "--no-viewer", "--no-worker", "--no-gusts", "--new-run").start()  # auth off: the default
    try:
        srv.post("/api/sim/resume")
        runs = [r["id"] for r in srv.get("/api/runs")]
        run_id = srv.get("/api/state")["run_id"]
        page_state, url = attacker_page_server
        page_state["html"] = ATTACK.format(port=srv.port)
        page = browser.new_page()
        page.goto(url)
        page.wait_for_function("window.attack && window.attack.done", timeout=20_000)
        attack = page.evaluate("window.attack")
        assert attack["ws"] == "refused 1006" and attack["sent"] == 0, attack  # refused in the handshake
        assert attack["post"] == "sent", attack  # the browser sent it (no-cors hides the answer) ...
        # ... and the server refused all of it: no run, no pause, no input, no human step stored
        assert [r["id"] for r in srv.get("/api/runs")] == runs and "pwned" not in str(srv.get("/api/runs"))
        st = srv.get("/api/state")
        assert st["paused"] is False and st["controller"] != "human" and st["run_id"] == run_id
        assert srv.get("/api/stats")["input_messages"] == 0
        assert sum(e["human_steps"] for e in srv.get(f"/api/runs/{run_id}/episodes")) == 0
    finally:
        srv.stop()
