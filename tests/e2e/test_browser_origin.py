"""What a browser may do to the trainer, in Debian's chromium (Playwright, no downloaded browser).

A page served from another loopback port (any site the trainer visits could do the same) tries to
fly the drone over ``/ws/control`` with take-over held, a ``no-cors`` ``text/plain`` POST that
starts a new run, and a form POST that pauses the sim: nothing of it may reach the sim or the
store (``app/security.py``'s Origin check). And the pages themselves (trainer with its 3D view,
dashboard, labeling, sign-in) work under their Content-Security-Policy: no violation reported.
"""

from __future__ import annotations

import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from app.bench.serverproc import Server, free_port
from app.store import Store, default_url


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

# Collects every CSP violation of a page (and its console's "Refused to ..." lines, below).
CSP_WATCH = """
window.__csp = [];
document.addEventListener("securitypolicyviolation",
  (e) => window.__csp.push(`${e.violatedDirective} ${e.blockedURI} ${e.sourceFile}:${e.lineNumber}`));
"""


def wait_js(page, expression: str, timeout: float = 30.0):
    """Poll a page until ``expression`` is truthy. Not ``page.wait_for_function``: that evals its
    predicate in the page, which the pages' policy (no 'unsafe-eval') rightly refuses."""
    from playwright.sync_api import Error

    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            if v := page.evaluate(expression):
                return v
        except Error as exc:  # the page navigated (the sign-in form reloads it): ask the new one
            if "context was destroyed" not in str(exc):
                raise
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {expression}")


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
        wait_js(page, "window.attack && window.attack.done", 20)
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


def test_the_pages_work_under_their_content_security_policy(tmp_path, browser):
    with Store(default_url(tmp_path)) as store:
        token = store.create_user(name="tess", role="trainer")[1]
    srv = Server(tmp_path, "--auth", "on", "--no-worker", "--no-gusts", "--new-run", "--mode", "autonomous",
                 token=token).start()
    try:
        # an ended episode with steps (the agent flies; a demonstration would wait for a person),
        # for the labeling page's replay
        srv.post("/api/sim/resume")
        srv.wait(lambda s: s["step"] >= 5, timeout=20)
        srv.post("/api/sim/reset")
        page = browser.new_page(viewport={"width": 1100, "height": 700})
        page.add_init_script(CSP_WATCH)
        refused, errors = [], []
        page.on("console", lambda m: refused.append(m.text) if "Content Security Policy" in m.text else None)
        page.on("pageerror", lambda e: errors.append(str(e)))

        # the sign-in form (an inline script, allowed by its hash) signs in and reloads the trainer page
        first = page.goto(srv.url + "/")
        assert first.status == 401 and "content-security-policy" in first.headers
        violations = page.evaluate("window.__csp")
        page.fill("#signin-token", token)
        page.click("#signin-form button[type=submit]")
        wait_js(page, "window.colTrainer && window.colTrainer.wsOpen")
        page.frame_locator("#view").locator("canvas").first.wait_for(timeout=60_000)  # viser, framed
        violations += page.evaluate("window.__csp")

        page.goto(srv.url + "/dashboard")
        wait_js(page, "document.querySelectorAll('#episodes-table tbody tr').length >= 1", 20)
        page.locator("#plot-return canvas").first.wait_for(timeout=10_000)  # uPlot
        violations += page.evaluate("window.__csp")

        page.goto(srv.url + "/label")
        wait_js(page, "window.colLabel && window.colLabel.loaded")  # three.js, through the import map
        assert page.evaluate("window.colLabel.webgl") is True
        violations += page.evaluate("window.__csp")
        assert violations == [] and refused == [] and errors == [], (violations, refused, errors)
    finally:
        srv.stop()


def test_the_docs_page_renders_from_our_own_files_under_its_policy(tmp_path, browser):
    """Issue 15, finding 11: ``/docs`` (Swagger UI) loads its script and style from the server
    (``frontend_assets/vendor/swagger-ui/``), never a CDN, and works under its policy."""
    srv = Server(tmp_path, "--no-viewer", "--no-worker", "--no-gusts").start()
    try:
        page = browser.new_page(viewport={"width": 1100, "height": 700})
        page.add_init_script(CSP_WATCH)
        requested, refused, errors = [], [], []
        page.on("request", lambda r: requested.append(r.url))
        page.on("console", lambda m: refused.append(m.text) if "Content Security Policy" in m.text else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        assert page.goto(srv.url + "/docs").status == 200
        n = wait_js(page, "document.querySelectorAll('.opblock').length >= 25 && "
                          "document.querySelectorAll('.opblock').length")  # fmt: skip
        foreign = [u for u in requested if not u.startswith(srv.url + "/") and not u.startswith("data:")]
        violations = page.evaluate("window.__csp")
        assert n >= 25 and foreign == [] and violations == [] and refused == [] and errors == [], (
            n, foreign, violations, refused, errors)
    finally:
        srv.stop()
