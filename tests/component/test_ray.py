"""Ray as the scale-out engine (extra ``col[ray]``): the benches' Ray tasks compute exactly what
their process pool computes, ``--ray`` names the extra when Ray is missing, nothing else imports
Ray, and a 4-trial ``col sweep`` finishes and reports its best config.

The tests share one Ray head on 127.0.0.1 (``ray start --head --block``, 2 CPUs, no dashboard,
every port fixed in one range from ``COL_TEST_RAY_PORT``, default 47100; the next range of 100
when that one is taken), reached by address; one test starts the benches' own local Ray
(``--ray`` without an address). The head is stopped (its process group) after the module.
"""

from __future__ import annotations

import csv
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import pytest

from col_core.bench import learn
from col_core.bench.runner import mean_se, parallel, require_ray
from col_core.cycle import run_protocol
from col_core.learn import sweep
from col_core.learn.bc import BCConfig
from tests.helpers import port_is_free, wait_for

ROOT = Path(__file__).resolve().parents[2]
# Ray Client gives up after ~60 s (5 + 10 + 15 s tries); a loaded CI box can take longer to
# start the server process behind a client's connection. Read when ray is first imported.
os.environ.setdefault("RAY_CLIENT_INITIAL_CONNECTION_TIMEOUT_S", "30")
FAST_BC = replace(BCConfig.realtime(), max_updates=10)
#: Offsets in the range of every port the head opens (workers: 10..60).
PORTS = {"port": 0, "node-manager-port": 1, "object-manager-port": 2, "ray-client-server-port": 3,
         "dashboard-agent-listen-port": 4, "dashboard-agent-grpc-port": 5, "runtime-env-agent-port": 6,
         "metrics-export-port": 7, "min-worker-port": 10, "max-worker-port": 60}


def _free_range(base: int) -> bool:
    return all(port_is_free(p) for p in range(base, base + PORTS["max-worker-port"] + 1))


@pytest.fixture(scope="module")
def ray_head():
    """A Ray head of 2 CPUs on a fixed port range (no dashboard), for this module:
    ``{"address": "127.0.0.1:PORT", "client": "ray://127.0.0.1:PORT"}`` (Ray Client's port)."""
    require_ray()
    first = int(os.environ.get("COL_TEST_RAY_PORT", "47100"))
    base = next((b for b in range(first, first + 1000, 100) if _free_range(b)), None)
    assert base is not None, f"no free range of {PORTS['max-worker-port'] + 1} ports from {first}"
    tmp = tempfile.mkdtemp(prefix="colray-")  # short: Ray's socket paths must fit in 107 bytes
    env = dict(os.environ, PYTHONPATH=str(ROOT), RAY_USAGE_STATS_ENABLED="0")
    cmd = [str(Path(sys.executable).with_name("ray")), "start", "--head", "--block", "--num-cpus=2",
           "--include-dashboard=false", "--node-ip-address=127.0.0.1", "--disable-usage-stats",
           f"--temp-dir={tmp}", *(f"--{k}={base + v}" for k, v in PORTS.items())]
    # Ray >= 2.61 turns token authentication on by default: a head (unlike a bare ``ray.init()``)
    # needs the token to exist first; this process and the benches then read the same one
    subprocess.run([cmd[0], "get-auth-token", "--generate"], env=env, check=True, capture_output=True)
    log = open(Path(tmp) / "head.log", "w")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    def accepting() -> bool:
        assert proc.poll() is None, (Path(tmp) / "head.log").read_text()[-3000:]
        with socket.socket() as s:
            return s.connect_ex(("127.0.0.1", base + PORTS["node-manager-port"])) == 0

    try:
        wait_for(accepting, 60, "the Ray head")
        yield {"address": f"127.0.0.1:{base}", "client": f"ray://127.0.0.1:{base + PORTS['ray-client-server-port']}"}
    finally:
        os.killpg(proc.pid, signal.SIGTERM)  # the head drains for up to 30 s: wait 5, then kill
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
        log.close()
        subprocess.run(["rm", "-rf", tmp], check=False)


@pytest.mark.slow
def test_parallel_gives_results_in_job_order_inline_and_on_ray(ray_head):
    jobs = [[1.0, 2.0, 4.0], [3.0], [5.0, 7.0]]
    seen = []
    inline = parallel(mean_se, jobs)
    assert parallel(mean_se, jobs, workers=2, ray=ray_head["address"],
                    on_done=lambda k, n, r: seen.append((k, n))) == inline
    assert seen == [(1, 3), (2, 3), (3, 3)]
    assert parallel(mean_se, jobs, workers=2, ray=ray_head["client"]) == inline  # Ray Client, as ray://HEAD:10001
    import ray

    assert not ray.is_initialized()  # the executor let go of the cluster


@pytest.mark.slow
def test_protocol_on_ray_gives_the_process_pools_numbers(ray_head):
    kw = dict(participants=2, episode_counts=(1,), conditions=("demo", "col"), eval_episodes=2, bc=FAST_BC)
    pool = run_protocol(workers=2, **kw)
    assert run_protocol(workers=2, ray=ray_head["address"], **kw) == pool
    assert all(r.samples_mean > 0 for r in pool)


@pytest.mark.slow
def test_learn_bench_on_a_local_ray_gives_the_process_pools_numbers():
    cfg = learn.LearnBenchConfig(env_steps=150, pretrain_steps=30, seeds=2, eval_every=50, eval_episodes=1,
                                 final_eval_episodes=2, workers=2, demos=2)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    pool = learn.run_lunar(cfg, methods=("col",), demonstrators=("clean",), td3=False)
    local_ray = learn.run_lunar(replace(cfg, ray="local"), methods=("col",), demonstrators=("clean",), td3=False)
    assert strip(local_ray) == strip(pool)
    assert [r["seed"] for r in pool] == [0, 1] and pool[0]["curve"] != pool[1]["curve"]


def test_ray_flag_names_the_extra_when_ray_is_missing(capsys):
    code = ("import sys; sys.modules['ray'] = None\n"  # import ray now fails, as without the extra
            "from col_core.bench.learn import main\n"
            "main(['protocol', '--ray'])")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    assert proc.returncode == 2
    assert "col[ray]" in proc.stderr and "pip install" in proc.stderr


def test_nothing_but_ray_features_import_ray():
    code = ("import sys, app.cli, app.main, app.worker.trainer, col_core.cycle, col_core.bench.learn, "
            "col_core.bench.protocol, col_core.learn.space, col_core.learn.run\n"
            "print('ray' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"


TINY = ["run.demos=2", "train.env_steps=200", "train.eval_every=50", "train.learning_starts=50",
        "train.eval_episodes=1", "train.final_eval_episodes=2", "algo.pretrain_steps=30",
        "algo.buffer_size=5000", "algo.batch_size=choice:32,64", "algo.actor_lr=loguniform:1e-4:1e-2"]


@pytest.mark.slow
def test_a_four_trial_sweep_finishes_and_reports_its_best_config(ray_head, tmp_path, capsys):
    argv = [x for p in TINY for x in ("--param", p)]
    argv += ["--samples", "4", "--ray", ray_head["address"], "--out", str(tmp_path)]
    t0 = time.perf_counter()
    assert sweep.main(argv) == 0
    out = capsys.readouterr().out
    print(f"4-trial sweep: {time.perf_counter() - t0:.0f} s")  # the figure the report quotes
    (path,) = tmp_path.glob("sweep-*.csv")
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == 4 and all(r["error"] == "" for r in rows)
    scores = [float(r["eval_return"]) for r in rows]
    assert scores == sorted(scores, reverse=True)  # best first
    assert {int(r["algo.batch_size"]) for r in rows} <= {32, 64}
    assert all(1e-4 <= float(r["algo.actor_lr"]) <= 1e-2 for r in rows)
    assert all(2 <= int(r["evaluations"]) <= 6 for r in rows)  # ASHA's grace: 2; at most all 6
    best = rows[0]
    assert f"best: algo.batch_size={best['algo.batch_size']}" in out
    assert f"(eval_return {float(best['eval_return']):.4g})" in out
    import ray

    assert not ray.is_initialized()
