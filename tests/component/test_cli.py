"""Smoke tests of the col command (tiny budgets)."""

from __future__ import annotations

import json

import pytest

from app.cli import main


def test_fly_prints_each_episode_and_a_summary(capsys):
    assert main(["fly", "--episodes", "2", "--seed", "4"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("episode   0:") and out[1].startswith("episode   1:")
    assert "landed (" in out[-1] and "scripted pilot, gusts on, 4 actions" in out[-1]


def test_fly_simulated_human_in_the_two_action_variant(capsys):
    assert main(["fly", "--episodes", "1", "--pilot", "human", "--actions", "2", "--no-gusts"]) == 0
    assert "human pilot, gusts off, 2 actions" in capsys.readouterr().out


def test_bench_env_reports_rates_and_the_overhead_ratio(capsys):
    assert main(["bench", "env", "--steps", "100", "--rounds", "1"]) == 0
    out = capsys.readouterr().out
    for label in ("control steps/s", "real-time factor", "bare mj_step(nstep=24)", "ours / bare"):
        assert label in out
    ratio = float(out.split("ours / bare (median ratio)")[1].split()[0])
    assert ratio > 0  # a measured speed ratio, reported (its value depends on the machine's load)


@pytest.mark.parametrize("argv", [["fly", "--episodes", "0"], ["fly", "--actions", "5"], ["nonsense"]])
def test_bad_arguments_exit_with_a_usage_error(argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2


@pytest.mark.parametrize("algo", ["col", "bc", "ddpg", "rlpd", "rlif", "hg-dagger"])
def test_train_writes_a_run_directory_and_eval_reads_its_checkpoint(tmp_path, capsys, algo):
    argv = ["train", "--env", "LunarLanderContinuous-v3", "--algo", algo, "--demos", "1", "--env-steps", "40",
            "--eval-every", "40", "--eval-episodes", "1", "--final-eval-episodes", "1",
            "--out", str(tmp_path), "--name", "run"] + (["--pretrain-steps", "10"] if algo == "col" else [])
    assert main(argv) == 0
    run = tmp_path / "run"
    assert (run / "config.json").is_file() and (run / "checkpoints" / "final.pt").is_file()
    header = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"eval_return", "phase"} <= set(header)
    capsys.readouterr()
    assert main(["eval", str(run / "checkpoints" / "final.pt"), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert "LunarLanderContinuous-v3, history k=0, 2 episodes" in out and "return" in out
    if algo == "rlpd":  # the preset's update-to-data ratio reached the trainer
        assert json.loads((run / "config.json").read_text())["train"]["updates_per_step"] == 4


def test_pretraining_ddpg_is_refused_with_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--algo", "ddpg", "--pretrain-steps", "5", "--env-steps", "10", "--out", str(tmp_path)])
    assert exc.value.code == 2 and "pre-training needs expert data" in capsys.readouterr().err


def test_eval_of_a_missing_checkpoint_is_a_usage_error(tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["eval", str(tmp_path / "nope.pt")])
    assert exc.value.code == 2
