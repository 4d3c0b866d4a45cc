"""``col sweep``'s search space (``col_core.learn.space``) and the Ray address check: parsing,
validation against the config dataclasses, applying a trial's values to a ``RunConfig``."""

from __future__ import annotations

import pytest

from col_core.bench.runner import check_ray_address
from col_core.learn import space as sp
from col_core.learn.losses import LossWeights
from col_core.learn.sweep import evaluations, specs_from


def test_specs_parse_to_typed_params():
    ps = {p.name: p for p in sp.space({
        "algo.actor_lr": "loguniform:1e-4:1e-2", "algo.batch_size": "choice:64,128", "train.env_steps": "2000",
        "algo.weights.bc": "uniform:0:2", "algo.hidden": "choice:64x64,128x128x128", "run.history": "none",
        "algo.grad_clip": "grid:none,1.0", "algo.pretrain_steps": "int:0:100", "run.demos": [5, 10]})}
    assert ps["algo.actor_lr"] == sp.Param("algo.actor_lr", "loguniform", (1e-4, 1e-2))
    assert ps["algo.batch_size"] == sp.Param("algo.batch_size", "choice", (64, 128))
    assert ps["train.env_steps"] == sp.Param("train.env_steps", "fixed", (2000,))
    assert ps["algo.hidden"].values == ((64, 64), (128, 128, 128))
    assert ps["run.history"].values == (None,) and ps["algo.grad_clip"].values == (None, 1.0)
    assert ps["algo.pretrain_steps"] == sp.Param("algo.pretrain_steps", "int", (0, 100))
    assert ps["run.demos"] == sp.Param("run.demos", "choice", (5, 10))  # a YAML list


@pytest.mark.parametrize("specs, message", [
    ({"algo.actor_lrr": "0.1"}, "did you mean actor_lr"),
    ({"algo.batch_size": "uniform:1:2"}, "use int:A:B"),
    ({"algo.actor_lr": "int:1:2"}, "use uniform:A:B"),
    ({"train.eval_every": "0"}, "eval_every >= 1"),
    ({"algo.expert_fraction": "choice:0.5,2"}, "expert_fraction must be in"),
    ({"algo.actor_lr": "loguniform:0:1"}, "LOW > 0"),
    ({"algo.actor_lr": "uniform:1:1"}, "LOW < HIGH"),
    ({"algo.actor_lr": "uniform:1"}, "two bounds"),
    ({"foo.x": "1"}, "run.FIELD, train.FIELD or algo.FIELD"),
    ({"run.train": "1"}, "through train.*"),
    ({"algo.weights": "1"}, "name one of its fields"),
    ({"run.algo": "choice:col,bc", "algo.actor_lr": "0.1"}, r"run.algo=bc"),
    ({"run.algo": "colx"}, "unknown algorithm"),
    ({"train.env_steps": "abc"}, "not of type int"),
    ({"algo.prioritized": "maybe"}, "not of type bool"),
])
def test_bad_specs_are_refused_with_the_reason(specs, message):
    with pytest.raises(sp.SpaceError, match=message):
        sp.space(specs)


def test_parse_needs_name_and_spec():
    assert sp.parse("algo.actor_lr = loguniform:1e-4:1e-2") == ("algo.actor_lr", "loguniform:1e-4:1e-2")
    for bad in ("algo.actor_lr", "=1", "algo.actor_lr="):
        with pytest.raises(sp.SpaceError, match="NAME=SPEC"):
            sp.parse(bad)


def test_a_trials_values_become_the_run_config():
    rc = sp.config({"run.algo": "col+qnorm", "run.demos": 3, "train.env_steps": 10, "algo.actor_lr": 1e-3,
                    "algo.weights.bc": 0.5})
    assert (rc.algo, rc.demos, rc.train.env_steps) == ("col+qnorm", 3, 10)
    assert rc.algo_overrides == {"actor_lr": 1e-3, "weights": LossWeights(bc=0.5)}
    assert sp.config({"run.algo": "bc", "algo.lr": 1e-3}).algo_overrides == {"lr": 1e-3}
    with pytest.raises(ValueError):
        sp.config({"algo.tau": 2.0})  # CoLConfig's own check


def test_asha_max_t_counts_every_evaluation():
    # after pre-training, at 50, 100, 150, 200 env steps, and the final one
    assert evaluations(sp.space({"train.env_steps": "200", "train.eval_every": "50"})) == 6
    assert evaluations(sp.space({"train.env_steps": "choice:100,200", "train.eval_every": "choice:50,100"})) == 6


def test_ray_addresses_are_checked():
    for good in ("local", "auto", "127.0.0.1:6379", "ray://head.example:10001"):
        assert check_ray_address(good) == good
    for bad in ("protocol", "ray://nohost", "http://x:1", ""):
        with pytest.raises(ValueError, match="--ray ADDRESS"):
            check_ray_address(bad)


def test_a_yaml_file_gives_the_space_and_the_command_line_wins(tmp_path):
    f = tmp_path / "sweep.yaml"
    f.write_text("samples: 6\nmetric: eval_success\nparams:\n  algo.actor_lr: loguniform:1e-4:1e-2\n"
                 "  algo.batch_size: [64, 128]\n  train.env_steps: 2000\n")
    specs, settings = specs_from(str(f), ["train.env_steps=500"])
    assert settings == {"samples": 6, "metric": "eval_success"}
    ps = {p.name: p for p in sp.space(specs)}
    assert ps["algo.batch_size"] == sp.Param("algo.batch_size", "choice", (64, 128))
    assert ps["train.env_steps"].values == (500,) and ps["algo.actor_lr"].kind == "loguniform"
    f.write_text("params: {}\nworkers: 3\n")
    with pytest.raises(sp.SpaceError, match="unknown keys workers"):
        specs_from(str(f), [])
