"""``col bench browser``: what a person at the trainer page waits for, measured in a real browser.

A real ``col serve`` (viewer, worker, SQLite store, calm air) on loopback and Debian's chromium
(Playwright, headless, software rendering, 1280x720). Each figure is a median and a p90 over
repeats; the times are the page's own clocks (``performance.now()``), so Playwright's polling does
not add to them except where said:

- page load: navigation start to the ``load`` event (``--loads`` fresh pages);
- first state: navigation start to the first HUD state the page receives;
- 3D view connected: navigation start to viser's canvas in the iframe (seen by Playwright: up to
  one of its polls late);
- key to HUD: Space pressed (Intervention mode) to the HUD's "input (server)" saying the server
  holds the take-over (a round trip through the server's 10 Hz state);
- take-over on / off: Space pressed / released to the HUD saying who flies ("YOU HAVE CONTROL" /
  "AGENT FLYING"): the input, the sim's next control step (10.5 Hz) and the next state;
- key to drone moving in the 3D view: W pressed on a demonstration waiting for the person to the
  end of the view's first animation frame with the drone's new pose, and that path in stages
  (``app/bench/motion.py``: server's input, sim step, viser push, pose in the view's page, frame);
- policy refresh after a demonstration: a demonstration flown down to its end with the keyboard
  (S held), from the page seeing the episode's end to it seeing a newer policy version; and the
  server's own ``policy_latency_s`` (samples committed to the version flying) of that version.
"""

from __future__ import annotations

import json
import random
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from app.bench.motion import MOTION_HOOK, measure_motion
from app.bench.serverproc import Server
from app.sim.timing import quantile
from col_core.bench.runner import command_line
from col_core.cli import Opt, every, parse

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]  # fmt: skip

# Marks in the page: the time (performance.now()) a key went down / up, and the first time each
# HUD element's text matched after the mark was reset.
WATCH = """() => {
  const B = window.__bench = {marks: {}, watch: {}};
  const el = (id) => document.getElementById(id);
  const rules = {server_held: ["hud-server-input", /take-over held/], human: ["hud-controller", /YOU HAVE CONTROL/],
                 agent: ["hud-controller", /AGENT FLYING/]};
  for (const [name, [id, re]] of Object.entries(rules)) {
    new MutationObserver(() => {
      if (B.watch[name] && re.test(el(id).textContent)) { B.marks[name] = performance.now(); B.watch[name] = false; }
    }).observe(el(id), {childList: true, characterData: true, subtree: true});
  }
  addEventListener("keydown", (e) => { if (e.code === "Space" && !e.repeat) B.marks.down = performance.now(); }, true);
  addEventListener("keyup", (e) => { if (e.code === "Space") B.marks.up = performance.now(); }, true);
}"""


def _wait(page, js: str, timeout_s: float = 30.0):
    page.wait_for_function(js, timeout=timeout_s * 1000)
    return page.evaluate(js)


def measure_loads(browser, url: str, n: int) -> dict[str, list[float]]:
    out = {"page load": [], "first state": [], "3D view connected": []}
    for _ in range(n):
        page = browser.new_page(viewport={"width": 1280, "height": 720}, bypass_csp=True)
        try:
            page.goto(url + "/")
            page.frame_locator("#view").locator("canvas").first.wait_for(timeout=60_000)
            view = page.evaluate("performance.now()")
            first = _wait(page, "window.colTrainer && window.colTrainer.firstStateAt")
            load = _wait(page, "performance.getEntriesByType('navigation')[0].loadEventEnd")
            out["page load"].append(load)
            out["first state"].append(first)
            out["3D view connected"].append(view)
        finally:
            page.close()
    return out


def measure_takeover(page, server: Server, n: int, seed: int = 0) -> dict[str, list[float]]:
    """``n`` presses of Space in Intervention mode; a press the sim does not answer within 5 s is
    left out (one held across an episode's start does not take the new episode over: the person
    presses again), and counted as ``skipped``."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    rng = random.Random(seed)  # presses at random phases of the 10 Hz state and 10.5 Hz control step
    server.post("/api/sim/mode", {"mode": "intervention"})
    page.evaluate(WATCH)
    out = {"key to HUD": [], "take-over on": [], "take-over off": []}
    page.locator("#hud-mode").click()  # the page has the keyboard focus
    skipped = 0
    for _ in range(n):
        try:
            page.evaluate("window.__bench.watch = {server_held: true, human: true}")
            page.keyboard.down("Space")
            marks = _wait(page, "(m => m.server_held && m.human && m)(window.__bench.marks)", 5)
            time.sleep(rng.uniform(0.4, 0.8))
            page.evaluate("window.__bench.watch = {agent: true}; delete window.__bench.marks.agent")
            page.keyboard.up("Space")
            off = _wait(page, "(m => m.agent && m)(window.__bench.marks)", 5)
        except PlaywrightTimeout:
            skipped += 1
            page.keyboard.up("Space")
            time.sleep(1.0)
            continue
        finally:
            page.evaluate("window.__bench.marks = {}; window.__bench.watch = {}")
        out["key to HUD"].append(marks["server_held"] - marks["down"])
        out["take-over on"].append(marks["human"] - marks["down"])
        out["take-over off"].append(off["agent"] - off["up"])
        time.sleep(rng.uniform(0.4, 0.8))
    print(f"take-over presses left out (no answer within 5 s): {skipped} of {n}", flush=True)
    return out


def measure_policy_refresh(page, server: Server, n: int) -> dict[str, list[float]]:
    server.post("/api/sim/mode", {"mode": "demonstration"})
    out = {"policy refresh after a demonstration": [], "server: samples to flying": []}
    state = "window.colTrainer.state"
    for _ in range(n):
        ended = page.evaluate(f"{state}.last_episode && {state}.last_episode.episode")
        page.keyboard.down("KeyS")  # descend to the end of the episode
        _wait(page, f"{state}.last_episode && {state}.last_episode.episode !== {json.dumps(ended)}", 120)
        page.keyboard.up("KeyS")
        t_end = page.evaluate("performance.now()")
        version = page.evaluate(f"{state}.policy_version")
        _wait(page, f"{state}.policy_version !== {json.dumps(version)}", 120)
        out["policy refresh after a demonstration"].append(page.evaluate("performance.now()") - t_end)
        latency = page.evaluate(f"{state}.policy_latency_s")
        if latency is not None:
            out["server: samples to flying"].append(1000 * latency)
    return out


def screenshot(browser, url: str, path: Path, settle_s: float = 10.0) -> None:
    """The trainer page at 1280x720 as a newcomer first sees it (the first-run guide, the follow
    camera), once the 3D view has rendered; saved as a 256-colour PNG (the README's picture)."""
    import io

    from PIL import Image

    page = browser.new_page(viewport={"width": 1280, "height": 720}, bypass_csp=True)
    try:
        page.goto(url + "/")
        page.frame_locator("#view").locator("canvas").first.wait_for(timeout=60_000)
        page.wait_for_function("window.colTrainer && window.colTrainer.wsOpen", timeout=30_000)
        time.sleep(settle_s)  # the view's first frames, the camera settled behind the drone
        png = Image.open(io.BytesIO(page.screenshot())).convert("RGB")
        png.quantize(colors=256, method=Image.Quantize.MAXCOVERAGE, dither=Image.Dither.NONE).save(path, optimize=True)
    finally:
        page.close()


def run(loads: int, takeovers: int, demos: int, shot: Path | None = None, motions: int = 20) -> dict:
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        server = Server(Path(tmp), "--no-gusts", "--new-run").start(timeout=180)  # a busy machine starts slowly
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
                try:
                    if shot is not None:
                        screenshot(browser, server.url, shot)
                    out = measure_loads(browser, server.url, loads)
                    page = browser.new_page(viewport={"width": 1280, "height": 720}, bypass_csp=True)
                    page.add_init_script(MOTION_HOOK)  # in the page and in the view's frame
                    page.goto(server.url + "/")
                    page.wait_for_function("window.colTrainer && window.colTrainer.wsOpen", timeout=30_000)
                    out |= measure_takeover(page, server, takeovers)
                    out |= measure_motion(page, server, motions)
                    out |= measure_policy_refresh(page, server, demos)
                finally:
                    browser.close()
        finally:
            server.stop()
    return out


def summary(samples: dict[str, list[float]]) -> dict[str, dict]:
    return {k: {"n": len(v), "median_ms": statistics.median(v) if v else None, "p90_ms": quantile(v, 0.9)}
            for k, v in samples.items()}


def report(stats: dict[str, dict], command: str) -> str:
    rows = [f"| {k} | {s['n']} | {s['median_ms']:.0f} | {s['p90_ms']:.0f} |" if s["n"] else f"| {k} | 0 | – | – |"
            for k, s in stats.items()]
    return "\n".join([f"`{command}` (loopback, headless chromium, 1280x720)", "",
                      "| what the person waits for | n | median (ms) | p90 (ms) |", "|---|---|---|---|", *rows])


@dataclass(frozen=True)
class BrowserBenchConfig:
    """How many of each thing the person waits for are timed."""

    loads: int = 10
    """Fresh page loads."""
    takeovers: int = 20
    """Space held / released in Intervention mode."""
    motions: int = 20
    """W presses on a waiting demonstration, timed to the drone moving in the 3D view."""
    demos: int = 5
    """Demonstrations flown to the end."""
    screenshot: str | None = None
    """First save the page at 1280x720 there (e.g. docs/trainer-1280x720.png)."""

    def __post_init__(self) -> None:
        if min(self.loads, self.takeovers, self.motions, self.demos) < 0:
            raise ValueError("--loads, --takeovers, --motions and --demos must be >= 0")


def options(argv: list[str] | None = None) -> BrowserBenchConfig:
    """``col bench browser``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(BrowserBenchConfig, argv, prog="col bench browser", description=__doc__.splitlines()[0],
                 shown={BrowserBenchConfig: every(BrowserBenchConfig, screenshot=Opt(metavar="PNG"))})


def main(argv: list[str] | None = None) -> int:
    """``col bench browser ARGS``."""
    c = options(argv)
    shot = None if c.screenshot is None else Path(c.screenshot)
    stats = summary(run(c.loads, c.takeovers, c.demos, shot, c.motions))
    print(report(stats, command_line("browser", argv)), flush=True)
    out = Path("data/bench")
    out.mkdir(parents=True, exist_ok=True)
    (out / time.strftime("browser-%Y%m%d-%H%M%S.json")).write_text(json.dumps(stats, indent=1))
    return 0
