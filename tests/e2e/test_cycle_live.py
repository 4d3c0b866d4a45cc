"""The whole cycle through a real server (``app/bench/cycle_live.py``) at toy sizes: simulated people
fly, take over, label; the budget switching function moves the run through the four stages;
the worker's policy after each stage is kept. No claim of improvement at these sizes."""

from __future__ import annotations

import numpy as np

import pytest

from col_core.learn.delay import shifted_pairs
from app.bench.cycle_live import STAGES, LiveCycleConfig, evaluate_stages, report, run_participant
from app.store import Store
from app.worker import LEARNER_FILE, read_checkpoint
from col_core.learn.checkpoint import history_of

pytestmark = pytest.mark.timeout(420)


def test_a_live_cycle_with_simulated_people(tmp_path):
    cfg = LiveCycleConfig(demo_episodes=1, intervention_episodes=1, evaluation_episodes=2, rl_episodes=1,
                          participants=1, pace=5.0, eval_episodes=3, worker_args="--ac-pretrain-steps 50",
                          timeout_s=300)
    res = run_participant(cfg, 0, tmp_path, log=lambda *_: None)
    by = {s.stage: s for s in res.stages}
    assert [s.stage for s in res.stages] == list(STAGES)
    assert all(by[s].episodes == cfg.budget()[s] for s in STAGES)
    # every switch logged, in the cycle's order, by the budget function
    assert [(w["from_mode"], w["to_mode"]) for w in res.switches] == list(zip(STAGES, STAGES[1:]))
    assert all(w["reason"].startswith("budget") for w in res.switches)
    # a BC policy after the human stages, the actor-critic's after evaluation and RL
    algos = {s: read_checkpoint(by[s].checkpoint)["algo"] for s in STAGES}
    assert algos == {"demonstration": "BC", "intervention": "BC", "evaluation": "CoL", "rl": "CoL"}
    # the server's run used the bench's history k (default 1), and every kept version says so
    assert cfg.history == 1 and all(history_of(read_checkpoint(by[s].checkpoint)).k == 1 for s in STAGES)
    assert by["demonstration"].human_samples > 50 and by["intervention"].human_samples >= by["demonstration"].human_samples
    # the evaluator's presses (live) and episode labels (replay) are in the store, and were learnt
    store = Store(f"sqlite:///{tmp_path / 'p0' / 'col.db'}")
    run_id = store.list_runs()[-1].id
    labels = store.labels_for_run(run_id)
    assert {lab.source for lab in labels} == {"live", "replay"}
    assert sum(lab.source == "replay" for lab in labels) == cfg.evaluation_episodes
    # the learner (version selection publishes judged versions only; its state between them is
    # the learner snapshot) has learnt every label
    learner = read_checkpoint(tmp_path / "p0" / "checkpoints" / f"run-{run_id}" / LEARNER_FILE)
    assert learner["metrics"]["labels_learned"] == len(labels)
    # nobody flew in the evaluation and RL stages: R_E did not grow past the pairs of the first two
    # stages' human steps (each with the person's action 0.3 s = 3 steps later, learn/delay.py)
    pairs = {}
    for e in store.episodes(run_id):
        human = np.array([s.controller == "human" for s in store.steps(e.id)], bool)
        pairs[e.mode] = pairs.get(e.mode, 0) + len(shifted_pairs(np.zeros(len(human), int), human, 3)[0])
    assert pairs.get("evaluation", 0) == pairs.get("rl", 0) == 0
    assert learner["metrics"]["expert_samples"] == pairs["demonstration"] + pairs["intervention"] > 0
    # the kept versions are the versions the selection kept
    for s in ("evaluation", "rl"):
        assert read_checkpoint(by[s].checkpoint)["version"] == by[s].version
    store.close()
    evaluate_stages(res, cfg)
    assert all(0 <= s.success_rate <= 100 for s in res.stages)
    # human time after each stage (the server's /api/runs/{id}/human-time): flying and watching grow
    # through the human stages, the evaluation's watching and labels add to it, RL costs nothing
    mins = [by[s].human_min for s in STAGES]
    assert 0 < mins[0] < mins[1] < mins[2] and mins[3] == pytest.approx(mins[2]), mins
    text = report([res], cfg, "test", res.wall_s)
    assert "| p0 |" in text and "history k=1" in text.splitlines()[0]
    assert "human minutes" in text and "CoL (live cycle)" in text
