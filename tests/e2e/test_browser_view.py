"""The 3D view through the app's ``/view/`` proxy, and the trainer page over TLS, in Debian's chromium.

"Connected" is the viewer's own count of browsers (``/api/stats``'s ``viewer.clients``): viser
counts a client once its page reported its camera over the websocket, and viser listens on
127.0.0.1 for the proxy alone (the iframe's URL is the app's ``/view/``).
"""

from __future__ import annotations


from app.bench.serverproc import Server
from app.store import Store, default_url
from app.tls import self_signed
from tests.helpers import not_blank, wait_for



def js(page, expression: str, timeout: float, what: str):
    """``expression``'s first truthy value in ``page`` (a page mid-navigation counts as not yet)."""
    from playwright.sync_api import Error

    def ask():
        try:
            return page.evaluate(expression)
        except Error as exc:
            if "context was destroyed" in str(exc):
                return None
            raise

    return wait_for(ask, timeout, what)


def view_clients(srv: Server) -> int:
    return srv.get("/api/stats").get("viewer", {}).get("clients", 0)


def wait_view_connected(srv: Server, timeout: float = 60.0) -> int:
    return wait_for(lambda: view_clients(srv) >= 1, timeout, "the 3D view to connect through /view/")


def test_the_3d_view_connects_through_the_proxy_and_comes_back_after_a_restart(tmp_path, browser):
    srv = Server(tmp_path, "--no-worker", "--no-gusts", "--new-run").start()  # loopback, sign-in off
    try:
        page = browser.new_page(viewport={"width": 1100, "height": 700})
        page.goto(srv.url + "/")
        js(page, "window.colTrainer && window.colTrainer.wsOpen", 30, "the page's websocket")
        # the twin loopback name (its own renderer process), the app's port, the proxied path
        assert page.get_attribute("#view", "src") == f"http://localhost:{srv.port}/view/"
        page.frame_locator("#view").locator("canvas").first.wait_for(timeout=60_000)
        wait_view_connected(srv)
        assert not_blank(page.locator("#view").screenshot()) > 5.0, "the 3D view looks blank"

        srv.stop()  # a restart on the same ports; the page stays open, nobody touches it
        js(page, "!window.colTrainer.wsOpen", 20, "the page to see the server gone")
        srv = Server(tmp_path, "--no-worker", "--no-gusts", port=srv.port, viser_port=srv.viser_port).start()
        js(page, "window.colTrainer.wsOpen", 60, "the page's websocket to reconnect")
        wait_view_connected(srv)  # viser's client alone would stay "inactive" in an unfocused iframe
    finally:
        srv.stop()


def test_the_trainer_page_over_tls_is_a_secure_context_that_flies_and_shows_the_view(tmp_path, browser):
    cert, key = self_signed(tmp_path / "tls")
    with Store(default_url(tmp_path)) as store:
        token = store.create_user(name="tess", role="trainer")[1]
    srv = Server(tmp_path, "--auth", "on", "--no-worker", "--no-gusts", "--new-run", "--mode", "intervention",
                 token=token, tls=(cert, key)).start()  # fmt: skip
    try:
        assert srv.url.startswith("https://")
        ctx = browser.new_context(viewport={"width": 1100, "height": 700}, ignore_https_errors=True)
        ctx.add_cookies([{"name": "col_token", "value": token, "url": srv.url}])
        page = ctx.new_page()
        assert page.goto(srv.url + "/").status == 200
        # https: a secure context, so the Gamepad API exists (over plain http on a LAN name it does not)
        assert page.evaluate("[location.protocol, window.isSecureContext, typeof navigator.getGamepads]") == [
            "https:", True, "function"]
        js(page, "window.colTrainer && window.colTrainer.wsOpen", 30, "the page's wss websocket")
        js(page, "window.colTrainer.state && window.colTrainer.state.mode === 'intervention'", 20, "a state")

        srv.post("/api/sim/resume")
        srv.wait(lambda s: s["controller"] == "agent" and not s["paused"], timeout=20)
        page.locator("#hud-controller").click()  # the page (not the view) has the keyboard
        page.keyboard.down("Space")  # take over, over wss
        srv.wait(lambda s: s["controller"] == "human", timeout=10)
        js(page, "document.getElementById('hud-controller').innerText.toUpperCase().includes('YOU')", 10,
           "the HUD to show the take-over")
        page.keyboard.up("Space")
        srv.wait(lambda s: s["controller"] == "agent", timeout=10)

        # sign-in on: the view is framed on the page's own host (where the cookie goes), over https
        assert page.get_attribute("#view", "src") == f"https://127.0.0.1:{srv.port}/view/"
        page.frame_locator("#view").locator("canvas").first.wait_for(timeout=60_000)
        wait_view_connected(srv)
        ctx.close()
    finally:
        srv.stop()
