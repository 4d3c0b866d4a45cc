"""The dashboard's main plot, success vs human minutes (Debian's chromium, a real server): after
some recorded episodes its axes are "human minutes" and "success", its points are the run's
``GET /api/runs/{id}/human-time`` curve, and the minutes to 50 / 80 / 90 % are written under it."""

import pytest

from app.bench.serverproc import Server
from app.store import Store

#: (mode, steps, human steps, outcome): at 10.5 Hz, 42 steps = 4 s, 21 steps = 2 s.
EPISODES = [("demonstration", 42, 42, "landed"),   # 4 s flown
            ("rl", 30, 0, "missed"),               # free: a point (4 s, 0 %)
            ("evaluation", 21, 0, "landed"),       # 2 s watched: (6 s, 50 %)
            ("intervention", 63, 21, "missed"),    # 2 s flown, 4 s watched: 12 s
            ("rl", 30, 0, "landed"), ("rl", 30, 0, "landed"), ("rl", 30, 0, "landed")]  # 12 s: 67, 75, 80 %
CURVE = [(4 / 60, 0.0), (6 / 60, 0.5), (12 / 60, 2 / 3), (12 / 60, 0.75), (12 / 60, 0.8)]


@pytest.fixture
def server(tmp_path):
    srv = Server(tmp_path, "--no-viewer", "--no-worker", "--no-gusts", "--new-run").start()
    yield srv
    srv.stop()


def test_dashboard_plots_success_against_human_minutes(server, browser):
    with Store(server.db) as store:
        run = store.create_run(name="recorded", env_id="col/QuadrotorLanding-v0", config={})
        for i, (mode, n, human, outcome) in enumerate(EPISODES):
            ep = store.start_episode(run_id=run, index=i, mode=mode, seed=i, model_hash="test")
            store.end_episode(episode_id=ep, outcome=outcome, success=outcome == "landed", ret=0.0, n_steps=n, human_steps=human, interventions=int(human > 0))
    # bypass_csp: the page forbids eval, which wait_for_function's polling of an expression uses
    page = browser.new_page(viewport={"width": 1280, "height": 900}, bypass_csp=True)
    page.goto(f"{server.url}/dashboard?run={run}")
    page.locator("#plot-human canvas").first.wait_for(timeout=20_000)
    page.wait_for_function("window.colDashboard.plots['plot-human'].data[0].length === 5", timeout=10_000)
    xs, ys = page.evaluate("window.colDashboard.plots['plot-human'].data")
    assert xs == pytest.approx([m for m, _ in CURVE]) and ys == pytest.approx([s for _, s in CURVE])
    # uPlot draws its axis labels on the canvas: read the plot's own axes
    assert page.evaluate("window.colDashboard.plots['plot-human'].axes.map(a => a.label)") == ["human minutes", "success"]
    summary = page.locator("#human-summary").inner_text()
    assert "human time 0.2 min (flying 0.1, watching 0.1, labeling 0.0)" in summary, summary
    assert "50 %: 0.1 min, 80 %: 0.2 min, 90 %: not reached" in summary, summary
    rows = page.locator("#human-table tbody tr").all_inner_texts()
    assert [r.split("\t")[0] for r in rows] == ["demonstration", "intervention", "evaluation", "rl", "total"], rows
