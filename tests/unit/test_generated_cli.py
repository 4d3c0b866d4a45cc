"""The command lines generated from the config dataclasses (col_core/cli.py): their defaults are
the configs', a bad value exits 2 with a message, and the command lines the docs quote parse to
the configs they mean (parsing only: nothing is trained)."""

from __future__ import annotations

import dataclasses

import pytest

from app.actor_critic import ActorCriticSettings
from app.cli import BENCHES
from app.train import train_options
from app.worker.__main__ import options as worker_options
from app.worker.trainer import WorkerConfig
from col_core.bench import cycle, pendulum, tracking
from col_core.cycle import FullCycleConfig
from col_core.learn.run import RunConfig
from col_core.learn.trainer import TrainConfig

WORKER = ["--db", "sqlite:///x.db", "--run-id", "3", "--ckpt-dir", "ckpt"]  # the required ones


def test_bench_defaults_are_the_configs():
    from col_core.bench.pendulum import PendulumBenchConfig
    from col_core.bench.tracking import TrackingBenchConfig

    assert pendulum.options([]).bench == PendulumBenchConfig()
    assert tracking.options([]).bench == TrackingBenchConfig()
    # col bench cycle: the config's defaults, except the landings evaluated after each stage,
    # the seed's 100 (the config's 50 keeps the tests short): the one difference, on purpose
    got = cycle.options([]).cycle
    assert got == dataclasses.replace(FullCycleConfig(), eval_episodes=100) == cycle.DEFAULTS
    assert FullCycleConfig().eval_episodes == 50


def test_train_and_worker_defaults_are_the_configs():
    a = train_options([])
    assert a.run == RunConfig() and a.train == TrainConfig()
    assert a.config().train.updates_per_step == 1 and a.config().algo_overrides == {}  # col's own
    assert train_options(["--algo", "rlpd"]).config().train.updates_per_step == 4  # the recipe's ratio
    w = worker_options(WORKER)
    assert w == WorkerConfig("sqlite:///x.db", 3, w.ckpt_dir)
    assert w.actor_critic == ActorCriticSettings() and w.actor_critic.col.pretrain_steps == 2000


@pytest.mark.parametrize("parse, argv, message", [
    (cycle.options, ["--rl-episodes", "x"], "--rl-episodes"),
    (cycle.options, ["--demo-episodes", "0"], "at least one demonstration"),  # FullCycleConfig's own check
    (cycle.options, ["--participants", "0"], "--participants"),
    (pendulum.options, ["--envs", "Pendulum-v9"], "Pendulum-v9"),
    (tracking.options, ["--seeds", "0"], "budgets must be >= 1"),
    (train_options, ["--algo", "nope"], "nope"),
    (train_options, ["--algo", "ddpg", "--ensemble", "3"], "--ensemble is a BC setting"),
    (train_options, ["--demos-from", "hf:x"], "minari:"),
    (train_options, ["--history", "-1"], "history"),
    (worker_options, ["--run-id", "3"], "--db"),  # a required option missing
    (worker_options, WORKER + ["--select-block", "-1"], "select_block"),
    (worker_options, WORKER + ["--reward-source", "stars"], "stars"),
])
def test_a_bad_value_exits_2_with_a_message(parse, argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        parse(argv)
    assert exc.value.code == 2
    out = capsys.readouterr()
    assert message in out.err + out.out


def test_documented_bench_command_lines_parse_to_their_configs():
    # docs/case_studies.md
    p = pendulum.options("--episodes 100 --seeds 1 --eval-every 20 --eval-episodes 3 --final-episodes 10 "
                         "--workers 2".split())
    assert (p.bench.episodes, p.bench.seeds, p.bench.eval_every, p.bench.eval_episodes, p.bench.final_episodes,
            p.bench.workers, p.save) == (100, 1, 20, 3, 10, 2, True)
    t = tracking.options("--episodes 500 --seeds 2 --batches 20 60 100 --motions static random --block 100 "
                         "--final-episodes 10 --workers 2 --no-save".split())
    assert (t.bench.batches, t.bench.motions, t.save) == ((20, 60, 100), ("static", "random"), False)
    # README: col bench cycle [--participants N] [--gusts] [--evaluation-episodes N] [--rl-episodes N]
    c = cycle.options("--participants 3 --gusts --evaluation-episodes 4 --rl-episodes 40".split())
    assert (c.participants, c.cycle.gusts, c.cycle.evaluation_episodes, c.cycle.rl_episodes) == (3, True, 4, 40)
    assert c.cycle.eval_episodes == 100 and c.workers == 2


def test_documented_bench_learn_command_lines_parse():
    from col_core.bench import learn

    # docs/learning.md
    a = learn.options("lunar --env-steps 20000 --pretrain-steps 5000 --seeds 3 --workers 2 --methods col-pt col-bc "
                      "bc+ddpg col+per --demonstrators clean --no-td3".split())
    assert (a.table, a.budget.env_steps, a.budget.pretrain_steps, a.budget.seeds, a.budget.workers) == (
        "lunar", 20000, 5000, 3, 2)
    assert (a.methods, a.demonstrators, a.td3, a.reward) == (("col-pt", "col-bc", "bc+ddpg", "col+per"), ("clean",),
                                                             False, ("dense",))
    assert learn.options(["lunar", "--reward", "sparse"]).reward == ("sparse",)
    a = learn.options("protocol --calm --participants 4 --episode-counts 20".split())
    assert (a.calm, a.participants, a.episode_counts) == (True, 4, (20,))
    a = learn.options(["quadrotor"])
    assert a.budget == learn.LearnBenchConfig() and a.methods == () and a.episode_counts == (4, 8, 12, 20)
    # docs/scale.md: --ray alone is a local Ray; --ray ADDRESS a cluster; before the table it is refused
    assert learn.options(["protocol", "--ray"]).budget.ray == "local"
    assert learn.options("protocol --ray ray://HEAD:10001 --workers 3".split()).budget.ray == "ray://HEAD:10001"
    with pytest.raises(SystemExit) as exc:
        learn.options(["--ray", "protocol"])
    assert exc.value.code == 2


def test_documented_train_command_lines_parse_to_their_configs():
    quad = "col/QuadrotorLanding-v0"
    # docs/learning.md
    r = train_options(f"--env {quad} --algo bc --demos 10 --demonstrator clean --ensemble 5".split()).config()
    assert (r.env_id, r.algo, r.demos, r.demonstrator, r.algo_overrides) == (quad, "bc", 10, "clean", {"ensemble": 5})
    r = train_options(f"--env {quad} --algo bc --demos 3 --seed 1 --history 0".split()).config()
    assert (r.demos, r.train.seed, r.history, r.k) == (3, 1, 0, 0)
    r = train_options("--env LunarLanderContinuous-v3 --algo col+qnorm --demos 2 --env-steps 1500".split()).config()
    assert (r.algo, r.demos, r.train.env_steps) == ("col+qnorm", 2, 1500)
    r = train_options("--algo col --critic-ensemble 10 --updates-per-step 20".split()).config()
    assert r.algo_overrides == {"critic_ensemble": 10} and r.train.updates_per_step == 20
    # docs/data.md
    r = train_options(f"--env {quad} --algo bc --demos-from minari:col/demo-v0".split()).config()
    assert r.demos_from == "minari:col/demo-v0" and r.delay_s == 0.3
    # the flags of --help before the generated CLI
    r = train_options("--pretrain-steps 5000 --q-scale mean_abs --noise none --pretrain-loss bc+q1 "
                      "--delay-compensation 0 --eval-every 40 --eval-episodes 1 --final-eval-episodes 2".split()).config()
    assert r.algo_overrides == {"pretrain_steps": 5000, "q_scale": "mean_abs", "noise": "none", "pretrain_loss": "bc+q1"}
    assert (r.delay_compensation, r.train.eval_every, r.train.eval_episodes, r.train.final_eval_episodes) == (0, 40, 1, 2)


def test_the_supervisors_worker_command_line_parses():
    # app/worker/supervisor.py's command, with the extra arguments that col serve and the tests pass
    w = worker_options(WORKER + ["--parent-pid", "123", "--ac-pretrain-steps", "50", "--reward-source", "preferences",
                                 "--delay-compensation", "0.2", "--advantage", "--select-block", "0"])
    assert (w.db_url, w.run_id, str(w.ckpt_dir), w.parent_pid, w.advantage) == ("sqlite:///x.db", 3, "ckpt", 123, True)
    ac = w.actor_critic
    assert (ac.col.pretrain_steps, ac.reward_source, ac.delay_compensation, ac.select_block) == (50, "preferences", 0.2, 0)
    assert ac.col == dataclasses.replace(ActorCriticSettings().col, pretrain_steps=50)  # the rest: the cycle's


def test_more_bench_defaults_are_the_configs():
    from col_core.bench import cybersteer, env_speed, morphing, onpolicy, pilots, preferences, requests, selection
    from col_core.learn.selection import SequentialTest

    assert env_speed.options([]) == env_speed.EnvBenchConfig()
    assert pilots.options([]) == pilots.PilotsBenchConfig()
    assert selection.options([]).sequential == SequentialTest()  # --max-episodes: the live worker's 20
    assert morphing.options([]) == morphing.MorphingBench()
    assert preferences.options([]) == preferences.PreferencesBenchConfig()
    assert requests.options([]).budget == requests.Budget() and requests.options([]).conditions == requests.CONDITIONS
    c = cybersteer.options([])
    assert c.bench == cybersteer.CyberSteerBenchConfig() and c.bench.module.fit_steps == 600  # the bench's, not 1500
    for table, steps in onpolicy.TABLE_STEPS.items():  # --env-steps: the table's own by default
        a = onpolicy.options([table])
        assert a.config() == onpolicy.replace(onpolicy.OnPolicyBenchConfig(), env_steps=steps)


@pytest.mark.parametrize("module, argv, message", [
    ("env_speed", ["--steps", "5"], "steps >= 10"),
    ("pilots", ["--episodes", "0"], "--episodes"),
    ("selection", ["--max-episodes", "3"], "max_episodes >= block"),  # SequentialTest's own check
    ("selection", ["--trials", "0"], "--trials"),
    ("morphing", ["--seeds", "0"], "budgets must be >= 1"),
    ("preferences", ["--teachers", "bob"], "bob"),
    ("preferences", ["--episodes", "1"], "--episodes >= 2"),
    ("requests", ["--rate", "1.5"], "--rate"),
    ("requests", ["--auc-episodes", "1"], "--auc-episodes"),
    ("requests", ["--estimator", "vibes"], "vibes"),
    ("requests", ["--conditions", "nobody"], "nobody"),
    ("cybersteer", ["--methods", "nonsense"], "nonsense"),
    ("cybersteer", ["--eval-episodes", "1"], "eval_episodes >= 2"),
    ("onpolicy", [], "table"),
    ("onpolicy", ["ppo-quad", "--actions", "5"], "--actions"),
    ("onpolicy", ["gcl", "--env-steps", "0"], "--env-steps"),
])
def test_a_bad_bench_value_exits_2_with_a_message(module, argv, message, capsys):
    import importlib

    with pytest.raises(SystemExit) as exc:
        importlib.import_module(f"col_core.bench.{module}").options(argv)
    assert exc.value.code == 2
    out = capsys.readouterr()
    assert message in " ".join((out.err + out.out).split())


def test_documented_lines_of_the_other_benches_parse_to_their_configs():
    from col_core.bench import cybersteer, env_speed, morphing, onpolicy, pilots, preferences, requests, selection

    # README.md
    assert env_speed.options("--steps 500 --rounds 2".split()) == env_speed.EnvBenchConfig(steps=500, rounds=2)
    assert pilots.options("--episodes 20".split()).episodes == 20
    a = onpolicy.options("dapg --seeds 3 --env-steps 5000".split())
    assert (a.table, a.bench.seeds, a.config().env_steps) == ("dapg", 3, 5000)
    assert cybersteer.options(["--env-only"]).env_only
    # docs/case_studies.md
    m = morphing.options("--seeds 2 --train-episodes 20 --test-episodes 5 --fit-steps 1000 --ddpg-episodes 15".split())
    assert m.bench == morphing.MorphingBenchConfig(ddpg_episodes=15) and m.save
    # docs/cybersteer.md
    c = cybersteer.options("--json data/logs/cybersteer-s2.json --verbose --seeds 2".split())
    assert (c.json, c.verbose, c.bench.seeds) == ("data/logs/cybersteer-s2.json", True, (2,))
    c = cybersteer.options("--env-only --eval-episodes 50".split())
    assert c.env_only and c.bench.eval_episodes == 50
    assert not cybersteer.options(["--no-interventions"]).bench.interventions
    # docs/onpolicy_irl.md
    a = onpolicy.options("ppo-quad --actions 2 3 4 --seeds 2 --env-steps 100000 --workers 1".split())
    assert (a.bench.actions, a.bench.seeds, a.config().env_steps, a.bench.workers) == ((2, 3, 4), 2, 100_000, 1)
    a = onpolicy.options("gail --gail-envs quad --calm --seeds 2 --env-steps 200000 --workers 2".split())
    assert (a.bench.gail_envs, a.bench.calm, a.config().env_steps, a.bench.workers) == (("quad",), True, 200_000, 2)
    a = onpolicy.options("gcl --seeds 2 --env-steps 100000 --workers 1".split())
    assert a.config() == onpolicy.OnPolicyBenchConfig(env_steps=100_000, seeds=2)
    a = onpolicy.options("ppo-quad --env-steps 128 --final-episodes 1 --demos 3 --gusts --no-save".split())
    assert (a.bench.final_eval_episodes, a.bench.demos, a.bench.gusts, a.save) == (1, 3, True, False)
    # docs/learning.md
    r = requests.options("--auc-only --participants 6 --demos 2 --auc-episodes 6".split())
    assert (r.auc_only, r.participants, r.budget.demos, r.budget.auc_episodes) == (True, 6, 2, 6)
    r = requests.options("--participants 3 --demos 2 --interventions 4 --eval 20".split())
    assert r.budget == requests.Budget(demos=2, interventions=4, eval_episodes=20) and not r.auc_only
    p = preferences.options("--seeds 5 --workers 1".split())
    assert p == preferences.PreferencesBenchConfig(seeds=5, workers=1)
    p = preferences.options("--teachers oracle noisy --budgets 25 50 --round 5".split())
    assert (p.teachers, p.budgets, p.round) == (("oracle", "noisy"), (25, 50), 5)
    assert selection.options("--trials 10 --max-episodes 30 --seed 1".split()).sequential.max_episodes == 30


@pytest.mark.parametrize("argv", [["--help"], ["bench", "--help"], ["train", "--help"]]
                         + [["bench", name, "--help"] for name in BENCHES])  # every bench, generated or not
def test_help_prints_and_exits_0(argv, capsys):
    from app.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    assert "usage: col" in capsys.readouterr().out


def test_help_of_optional_fields_shows_clean_choices(capsys):
    # a field typed ``Literal[...] | None`` or ``int | None``: tyro would list ``None`` among the choices
    with pytest.raises(SystemExit):
        train_options(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--q-scale {none,mean_abs}" in out and "--noise {ou,gaussian,none}" in out
    assert "--pretrain-steps INT" in out and "--name STR" in out and "{None" not in out
    assert "--ensemble N" in out  # a metavar of the field's own is kept
    # the values parse as before: a choice, and None (the default) spelled out
    assert train_options(["--q-scale", "mean_abs"]).config().algo_overrides == {"q_scale": "mean_abs"}
    assert train_options(["--q-scale", "None"]).config().algo_overrides == {}


def test_cycle_live_command_lines_keep_their_spellings():
    from app.bench.cycle_live import LiveCycleConfig, options

    assert options([]).cycle == LiveCycleConfig() and options([]).first_participant == 0
    # README.md and docs/learning.md
    a = options("--participants 2 --demos 3 --interventions 4 --evaluations 5 --rl 6 --pace 8".split())
    assert a.cycle == LiveCycleConfig(demo_episodes=3, intervention_episodes=4, evaluation_episodes=5, rl_episodes=6,
                                      participants=2, pace=8.0)
    a = options("--participants 6 --rl 40 --gusts --first-participant 3".split())
    assert (a.cycle.participants, a.cycle.rl_episodes, a.cycle.gusts, a.first_participant) == (6, 40, True, 3)
    # a value that starts with a dash, as argparse read it (docs/learning.md: version selection off)
    assert options(["--worker-args", "--select-block 0"]).cycle.worker_args == "--select-block 0"
    a = options(["--participants", "3", "--rl", "40", "--gusts", "--worker-args", "--ac-updates-per-step 4"])
    assert (a.cycle.worker_args, a.cycle.gusts) == ("--ac-updates-per-step 4", True)
    a = options("--eval-episodes 10 --history 0 --work-dir data/live".split())
    assert (a.cycle.eval_episodes, a.cycle.history, a.work_dir) == (10, 0, "data/live")


@pytest.mark.parametrize("argv, message", [
    (["--rl", "0"], "every stage needs at least one episode"),
    (["--pace", "0"], "--pace"),
    (["--history", "-1"], "--history"),
    (["--first-participant", "-1"], "--first-participant"),
    (["--worker-args", "'"], "--worker-args"),
    (["--timeout-s", "5"], "--timeout-s"),  # not an option of the command line
])
def test_a_bad_cycle_live_value_exits_2_with_a_message(argv, message, capsys):
    from app.bench.cycle_live import options

    with pytest.raises(SystemExit) as exc:
        options(argv)
    assert exc.value.code == 2
    out = capsys.readouterr()
    assert message in " ".join((out.err + out.out).split())


def test_serve_defaults_are_the_servers_settings():
    from pathlib import Path

    from app.serve import options
    from app.settings import Settings

    # the one difference: --data-dir is relative to the working directory, as before
    assert options([]).settings() == Settings(data_dir=Path("data"))
    assert options([]).port == 8000 and options([]).tls() is None


def test_documented_serve_command_lines_parse_to_their_settings(tmp_path):
    from app.serve import options

    # README.md
    a = options("--host 0.0.0.0 --port 9000 --db sqlite:///x.db --viser-port 9090 --new-run --mode evaluation "
                "--switching budget --budget 4 4 10".split())
    s = a.settings()
    assert (s.host, a.port, s.db, s.viser_port, s.new_run, s.mode, s.switching, s.budget, s.auth) == (
        "0.0.0.0", 9000, "sqlite:///x.db", 9090, True, "evaluation", "budget", (4, 4, 10), "on")
    # docs: --history, --mode requested-intervention --request-rate, --worker-args, repeated --allowed-host
    s = options("--history 0 --mode requested-intervention --request-rate 0.1".split()).settings()
    assert (s.history, s.mode, s.request_rate) == (0, "requested-intervention", 0.1)
    s = options(["--worker-args", "--reward-source preferences", "--delay-compensation", "0.2"]).settings()
    assert s.worker_args == ("--reward-source", "preferences", "--delay-compensation", "0.2")
    s = options("--allowed-host col.lan --allowed-host col.example.org:443".split()).settings()
    assert s.allowed_hosts == ("col.lan", "col.example.org:443")
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    cert.write_text("c"), key.write_text("k")
    assert options(["--tls-cert", str(cert), "--tls-key", str(key)]).tls() == (str(cert), str(key))
    # the servers the tests and benches start (app/bench/serverproc.py, app/bench/cycle_live.py)
    s = options("--port 8123 --viser-port 8124 --data-dir d --auth on --no-viewer --no-worker --no-gusts "
                "--new-run --mode autonomous --pace 5 --seed 3 --run-name r".split()).settings()
    assert (s.auth, s.viewer, s.worker, s.gusts, s.new_run, s.mode, s.pace, s.seed, s.run_name, str(s.data_dir)) == (
        "on", False, False, False, True, "autonomous", 5.0, 3, "r", "d")
    s = options(["--switching", "budget", "--budget", "1", "1", "2", "--history", "1",
                 "--worker-args", "--ac-pretrain-steps 50"]).settings()
    assert (s.budget, s.worker_args) == ((1, 1, 2), ("--ac-pretrain-steps", "50"))


@pytest.mark.parametrize("argv, message", [
    (["--port", "0"], "ports must be in 1..65535"),
    (["--pace", "200"], "--pace"),
    (["--request-rate", "1"], "--request-rate must be in (0, 1)"),
    (["--budget", "1", "-1", "2"], "--budget"),
    (["--budget", "1", "2"], "--budget"),
    (["--mode", "flying"], "flying"),
    (["--host", "0.0.0.0", "--auth", "off"], "only allowed on a loopback host"),
    (["--allowed-host", "col.lan:99999"], "not a host[:port]"),
    (["--tls-cert", "cert.pem"], "go together"),
    (["--delay-compensation", "-1"], "--delay-compensation"),
    (["--worker-args", "'"], "--worker-args"),
])
def test_a_bad_serve_value_exits_2_with_a_message(argv, message, capsys):
    from app.serve import options

    with pytest.raises(SystemExit) as exc:
        options(argv)
    assert exc.value.code == 2
    out = capsys.readouterr()
    assert message in " ".join((out.err + out.out).split())


def test_sweep_command_lines_parse_as_documented():
    from col_core.learn import sweep

    assert sweep.options([]) == sweep.SweepConfig() and sweep.SweepConfig().ray == "local"
    # docs/scale.md
    a = sweep.options("--param run.algo=col+qnorm --param train.env_steps=20000 --param algo.actor_lr=loguniform:1e-4:1e-2 "
                      "--param algo.batch_size=choice:256,512 --samples 8 --workers 2 --ray ray://HEAD:10001 "
                      "--config sweep.yaml".split())
    assert a.param == ("run.algo=col+qnorm", "train.env_steps=20000", "algo.actor_lr=loguniform:1e-4:1e-2",
                       "algo.batch_size=choice:256,512")
    assert (a.samples, a.workers, a.ray, a.config, a.metric) == (8, 2, "ray://HEAD:10001", "sweep.yaml", None)
    assert sweep.options(["--ray", "--samples", "2"]).ray == "local"  # --ray alone: a local Ray
    a = sweep.options("--metric eval_success --grace 3 --reduction-factor 3 --seed 1 --out data/s".split())
    assert (a.metric, a.grace, a.reduction_factor, a.seed, a.out) == ("eval_success", 3, 3.0, 1, "data/s")


@pytest.mark.parametrize("argv, message", [
    (["--ray", "not an address"], "--ray ADDRESS"),
    (["--metric", "loss"], "loss"),
    (["--reduction-factor", "1"], "reduction factor > 1"),
    (["--samples", "0"], "samples >= 1"),
])
def test_a_bad_sweep_value_exits_2_with_a_message(argv, message, capsys):
    from col_core.learn import sweep

    with pytest.raises(SystemExit) as exc:
        sweep.options(argv)
    assert exc.value.code == 2
    out = capsys.readouterr()
    assert message in " ".join((out.err + out.out).split())


def test_label_and_attack_bench_command_lines_parse_to_their_configs():
    from app.bench import attack, label

    label_options, attack_options = label.options, attack.options
    assert label_options([]) == label.LabelBenchConfig()
    c = label_options("--seconds 5 --labelers 3 --think-s 0 --episodes 2 --no-worker --no-baseline".split())
    assert c == label.LabelBenchConfig(seconds=5, labelers=3, think_s=0, episodes=2, worker=False, baseline=False)
    # README.md: col bench attack [--examples N] [--seconds S] [--connections N]
    a = attack_options("--examples 3 --seconds 2 --connections 4 --no-worker --no-viewer --json r.json".split())
    assert a.attack == attack.AttackConfig(examples=3, seconds=2, connections=4, worker=False, viewer=False)
    assert a.json == "r.json" and attack_options([]).attack == attack.AttackConfig()
    for parse, argv in ((label_options, ["--labelers", "0"]), (attack_options, ["--body-mb", "0"])):
        with pytest.raises(SystemExit) as exc:
            parse(argv)
        assert exc.value.code == 2


def test_the_other_live_bench_command_lines_parse_to_their_configs():
    from app.bench import browser, browser_tls, export, serve

    assert serve.options([]) == serve.ServeBenchConfig() and browser.options([]) == browser.BrowserBenchConfig()
    assert browser_tls.options([]) == browser_tls.BrowserTlsBenchConfig() and export.options([]) == export.ExportBenchConfig()
    # README.md, docs/trainer.md, docs/*.md
    assert serve.options("--seconds 5 --hour-seconds 0 --pace 10".split()) == serve.ServeBenchConfig(5, 0, 10)
    b = browser.options("--loads 2 --takeovers 3 --demos 1 --screenshot docs/trainer-1280x720.png".split())
    assert (b.loads, b.takeovers, b.demos, b.screenshot) == (2, 3, 1, "docs/trainer-1280x720.png")
    t = browser_tls.options("--loads 1 --tries 3 --motions 5 --variants https http".split())
    assert (t.loads, t.tries, t.motions, t.variants) == (1, 3, 5, ("https", "http"))
    assert export.options("--hours 0.5 --repeats 2".split()) == export.ExportBenchConfig(0.5, 2)
    for parse, argv in ((serve.options, ["--pace", "0"]), (browser_tls.options, ["--variants", "ftp"]),
                        (browser_tls.options, ["--loads", "0"]), (export.options, ["--hours", "0"])):
        with pytest.raises(SystemExit) as exc:
            parse(argv)
        assert exc.value.code == 2


def test_fly_and_eval_command_lines_parse_as_documented(capsys):
    import dataclasses as dc

    from app.cli import EvalCommand
    from col_core.cli import parse
    from col_core.evaluate import FlyConfig

    # README.md: col fly [--pilot scripted|human] [--episodes N] [--seed S] [--no-gusts] [--actions 2|3|4]
    f = parse(FlyConfig, "--pilot human --episodes 3 --seed 2 --no-gusts --actions 2".split(), prog="col fly")
    assert f == FlyConfig(episodes=3, seed=2, gusts=False, pilot="human", actions=2) and parse(FlyConfig, [], prog="f") == FlyConfig()
    # README.md: col eval CHECKPOINT [--episodes 100]; its seed: the training runs' evaluation states
    e = parse(EvalCommand, "data/runs/r/checkpoints/final.pt --episodes 100 --env col/QuadrotorLanding-v0".split(),
              prog="col eval")
    assert (e.checkpoint, e.episodes, e.env) == ("data/runs/r/checkpoints/final.pt", 100, "col/QuadrotorLanding-v0")
    assert e.seed == TrainConfig().eval_seed and dc.replace(e, seed=1).seed == 1
