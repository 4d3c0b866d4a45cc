"""``col bench attack`` at a tiny budget on a real server: every attack runs, and none of it gets a
5xx, crashes the server, leaves a frame unanswered as documented or stores a label twice (the
figures, pace and memory, are the bench's to report: docs/api.md, "Hardening, measured")."""

from __future__ import annotations

from app.bench_attack import AttackConfig, report, run


def test_a_small_attack_meets_no_5xx_no_crash_and_no_duplicate(tmp_path):
    cfg = AttackConfig(examples=1, seconds=1.0, bodies=2, body_mb=2.0, label_ids=2, label_repeats=2,
                       connections=3, flood_rate=50.0, worker=False, viewer=False)  # fmt: skip
    result = run(cfg, out_dir=tmp_path)
    text = report(result, "test")
    phases = result["phases"]
    assert set(phases) == {"baseline", "openapi", "websocket", "bodies", "labels", "flood"}
    assert phases["openapi"]["cases"] >= 50 and phases["openapi"]["5xx"] == 0, text
    assert phases["websocket"]["cases"] >= 500 and phases["websocket"]["failures"] == 0, text
    assert phases["bodies"]["cases"] >= 2 and set(phases["bodies"]["status"]) == {"413"}, text
    assert phases["labels"]["stored_once"] == 2 and phases["labels"]["5xx"] == 0, text
    assert result["server_alive"] and result["tracebacks_in_log"] == 0, text
