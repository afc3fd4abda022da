"""The training loop end to end on a small env: logs, checkpoints, resume, NaN, bad checkpoints."""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import warnings

import numpy as np
import pytest
import torch
import tyro

from mvp.cli import main
from mvp.encoders.frozen import bf16_native
from mvp.envs import PixMCEnv
from mvp.rl.build import make_run_env
from mvp.rl.config import TrainConfig, config_from_dict
from mvp.rl.evaluate import evaluate, load_policy, success_by_view, wilson_interval
from mvp.rl.ppo import PPOConfig
from mvp.rl.records import RecordError
from mvp.rl.runner import Runner, train
from mvp.runs import NonFiniteLossError
from mvp.runs.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


def small(run_dir: str, **kw) -> TrainConfig:
    base = dict(
        task="FrankaReach",
        num_envs=8,
        iterations=2,
        run_dir=run_dir,
        progress=False,
        tensorboard=False,
        ppo=PPOConfig(num_steps=16, epochs=2, num_minibatches=2),
    )
    return TrainConfig(**{**base, **kw})


def test_two_iterations_write_logs_and_checkpoint(tmp_path) -> None:
    summary = train(small(str(tmp_path), tensorboard=True))
    assert summary["iterations"] == 2 and summary["env_steps"] == 2 * 16 * 8
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2]
    for key in (
        "success_rate",
        "episode_return",
        "policy_loss",
        "value_loss",
        "entropy",
        "approx_kl",
        "learning_rate",
        "env_steps_per_s",
        "update_time",
        "reward/distance",
        "reward/action_penalty",
    ):
        assert key in rows[0], key
    assert rows[1]["learning_rate"] < rows[0]["learning_rate"]  # cosine decay
    assert (tmp_path / "metrics.csv").read_text().startswith("iteration,env_steps")
    assert list((tmp_path / "tb").iterdir())
    config = json.loads(pathlib.Path(tmp_path / "config.json").read_text())
    assert config["learning_rate"] == 0.0  # as given: the preset's, chosen once by the run
    assert rows[0]["learning_rate"] < 1e-3 == summary["learning_rate"]  # FrankaReach preset
    ckpt = load_checkpoint(tmp_path / "checkpoint.pt", "ppo")
    assert ckpt["iteration"] == 2 and ckpt["task"] == "FrankaReach" and ckpt["kind"] == "ppo"


@pytest.mark.parametrize("normalize", [False, True])
def test_resume_reproduces_uninterrupted_run(tmp_path, normalize) -> None:
    # normalize: the running statistics of the state and of the returns travel in the checkpoint.
    ppo = PPOConfig(
        num_steps=16,
        epochs=2,
        num_minibatches=2,
        normalize_obs=normalize,
        normalize_value=normalize,
    )
    full = small(str(tmp_path / "full"), iterations=4, ppo=ppo)
    train(full)
    part = small(str(tmp_path / "part"), iterations=4, checkpoint_every=2, ppo=ppo)
    runner = Runner(part)
    runner.train_iteration()
    runner.train_iteration()
    runner.save()
    runner.close()  # "killed" after iteration 2
    train(TrainConfig(resume=str(tmp_path / "part"), progress=False))
    rows_full = [
        json.loads(x) for x in (tmp_path / "full" / "metrics.jsonl").read_text().splitlines()
    ]
    rows_part = [
        json.loads(x) for x in (tmp_path / "part" / "metrics.jsonl").read_text().splitlines()
    ]
    assert [r["iteration"] for r in rows_part] == [3, 4]
    for a, b in zip(rows_full[2:], rows_part, strict=True):
        for key in ("policy_loss", "value_loss", "entropy", "episode_return", "learning_rate"):
            assert a[key] == b[key], key


def test_a_killed_run_resumes_with_each_iteration_logged_once(tmp_path) -> None:
    cfg = small(str(tmp_path), iterations=4, checkpoint_every=2)
    runner = Runner(cfg)
    real_iteration = runner.train_iteration

    def killed_during_iteration_4() -> dict[str, float]:
        if runner.iteration == 3:  # iterations 1-3 logged, the checkpoint holds iteration 2
            raise KeyboardInterrupt
        return real_iteration()

    runner.train_iteration = killed_during_iteration_4
    with pytest.raises(KeyboardInterrupt):
        runner.train()
    runner.close()
    assert len((tmp_path / "metrics.jsonl").read_text().splitlines()) == 3
    summary = train(TrainConfig(resume=str(tmp_path), progress=False))
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4]
    csv_lines = (tmp_path / "metrics.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in csv_lines] == ["iteration", "1", "2", "3", "4"]
    # wall-clock over both sessions: at least the four logged iterations' own times
    assert summary["wall_clock_s"] >= 0.99 * sum(r["iteration_time"] for r in rows)


def test_a_resumed_run_appends_to_the_csv_columns_it_finds(tmp_path) -> None:
    """A run from an older version with other columns: the resumed rows follow the file's
    header (metrics.jsonl keeps every key)."""
    import csv

    cfg = small(str(tmp_path), iterations=3, checkpoint_every=2)
    runner = Runner(cfg)
    for _ in range(2):
        runner.train_iteration()
    runner.save()
    runner.close()
    old_columns = ["success_rate", "iteration", "env_steps"]
    with open(tmp_path / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=old_columns)
        writer.writeheader()
        writer.writerows({"success_rate": 0, "iteration": i, "env_steps": 128 * i} for i in (1, 2))
    train(TrainConfig(resume=str(tmp_path), progress=False))
    with open(tmp_path / "metrics.csv", newline="") as f:
        reader = csv.reader(f)
        assert next(reader) == old_columns
        rows = list(reader)
    assert [r[1:] for r in rows] == [["1", "128"], ["2", "256"], ["3", "384"]]


def test_cabinet_runs_log_and_evaluate_the_opened_criterion(tmp_path) -> None:
    """Also: a run with a task option trains and evaluates that variant of the task."""
    cfg = small(
        str(tmp_path), task="KukaCabinet", num_envs=2, iterations=1, task_options=("pull=true",)
    )
    cfg.ppo = PPOConfig(num_steps=8, epochs=1, num_minibatches=2)
    summary = train(cfg)
    row = json.loads((tmp_path / "metrics.jsonl").read_text().splitlines()[0])
    assert row["criterion/opened"] == 0.0  # no episode has ended yet
    assert "reward/pull" in row  # the option's reward term
    assert json.loads((tmp_path / "config.json").read_text())["task_options"] == ["pull=true"]
    policy = load_policy(str(tmp_path), num_envs=1, seed=0)
    policy.env.close()
    assert policy.env.task.pull and policy.cfg.task_options == ("pull=true",)
    assert summary["final_criterion/opened"] == 0.0
    result = evaluate(str(tmp_path), episodes=2, num_envs=2, video_episodes=0)
    opened = result["criteria"]["opened"]
    lo, hi = opened["ci95"]
    assert 0.0 <= lo <= opened["rate"] <= hi <= 1.0
    assert opened["rate"] >= result["success_rate"]  # the spec's success implies it
    assert list(result["criteria"]) == ["opened", "once"]
    assert json.loads((tmp_path / "eval.json").read_text())["criteria"] == result["criteria"]
    assert result["task_options"] == ["pull=true"]


def test_the_task_version_reaches_the_env_and_stays_with_the_run(tmp_path) -> None:
    v0 = tmp_path / "v0"
    train(small(str(v0), iterations=1, task_version=0))
    assert json.loads((v0 / "config.json").read_text())["task_version"] == 0
    assert json.loads((v0 / "summary.json").read_text())["task_version"] == 0
    assert load_checkpoint(v0 / "checkpoint.pt", "ppo")["task_version"] == 0
    policy = load_policy(str(v0), num_envs=1, seed=0)
    policy.env.close()
    assert policy.env.task.id == "FrankaReach-v0" and policy.env.task.arm_target_bound is None
    plain = make_run_env(small(str(tmp_path)), 1, 0)  # the default: the benchmark's rules
    plain.close()
    assert plain.task.id == "FrankaReach-v1" and plain.task.arm_target_bound == 0.3
    assert tyro.cli(TrainConfig, args=["--task-version", "0"]).task_version == 0


def test_a_config_of_an_earlier_mvp_is_refused_clearly() -> None:
    with pytest.raises(RecordError, match="names no task version"):
        config_from_dict({"task": "FrankaMove", "arm_target_lead": 0.3})
    with pytest.raises(CheckpointError, match="settings this mvp does not know"):
        config_from_dict({"task": "FrankaMove", "task_version": 0, "arm_target_lead": 0.3})
    cfg = config_from_dict({"task": "FrankaMove", "task_version": 0, "task_options": ["a=1"]})
    assert cfg.task_version == 0 and cfg.task_options == ("a=1",)


def test_resume_and_eval_keep_the_runs_own_version(tmp_path) -> None:
    """A v0 run resumes and evaluates under v0's rules, whatever the benchmark's version, and
    says which; --init-from a run of another version is refused by name."""
    v0 = tmp_path / "v0"
    train(small(str(v0), iterations=1, task_version=0))
    runner = Runner(TrainConfig(resume=str(v0), iterations=2, progress=False))  # trains on
    runner.close()
    assert runner.cfg.task_version == 0 and runner.env.task.id == "FrankaReach-v0"
    result = evaluate(str(v0), episodes=2, num_envs=2, video_episodes=0)
    assert result["task_version"] == 0
    assert json.loads((v0 / "eval.json").read_text())["task_version"] == 0
    with pytest.raises(CheckpointError, match=r"FrankaReach-v0's rules.*FrankaReach-v1"):
        train(small(str(tmp_path / "v1"), init_from=str(v0)))


def test_init_from_starts_a_new_run_from_another_runs_networks(tmp_path) -> None:
    ppo = PPOConfig(num_steps=16, epochs=2, num_minibatches=2, normalize_obs=True)
    train(small(str(tmp_path / "first"), ppo=ppo))
    first = load_checkpoint(tmp_path / "first" / "checkpoint.pt", "ppo")
    # Episodes of a few hundred steps do not end in 2 x 16 steps: give the source a window.
    first["episodes"] = {"success": [1.0, 0.0, 1.0, 1.0], "return": [5.0] * 4, "length": [9] * 4}
    save_checkpoint(tmp_path / "first" / "checkpoint.pt", first, "ppo")
    cfg = small(str(tmp_path / "next"), ppo=ppo, init_from=str(tmp_path / "first"))
    runner = Runner(dataclasses.replace(cfg, learning_rate=1e-4, iterations=3))
    state = runner.model.state_dict()
    assert all(torch.equal(state[k], v) for k, v in first["model"].items())  # normaliser too
    adam = runner.ppo.optimizer.state_dict()["state"]
    assert all(
        torch.equal(adam[i]["exp_avg_sq"], first["optimizer"]["state"][i]["exp_avg_sq"])
        for i in adam
    )
    assert runner.iteration == 0  # a new run: its own budget and schedule ...
    row = runner.train_iteration()
    assert row["iteration"] == 1 and row["learning_rate"] < 1e-4
    assert row["success_rate"] == 0.75 and row["episode_return"] == 5.0  # the source's window
    assert row["env_steps"] == 256 + 16 * 8  # ... on top of the source's experience
    runner.close()
    source = {"run": str(tmp_path / "first"), "iteration": 2, "env_steps": 256, "task_options": []}
    assert runner.init_source == source
    # Resuming the new run keeps what it started from and does not load the source again.
    part = small(str(tmp_path / "part"), ppo=ppo, init_from=str(tmp_path / "first"))
    runner = Runner(dataclasses.replace(part, iterations=2))
    runner.train_iteration()
    runner.save()
    runner.close()
    summary = train(TrainConfig(resume=str(tmp_path / "part"), progress=False))
    assert summary["iterations"] == 2 and summary["init_from"] == source
    assert summary["env_steps"] == 256 + 2 * 16 * 8
    config = json.loads((tmp_path / "part" / "config.json").read_text())
    assert config["init_from"] == str(tmp_path / "first")
    assert tyro.cli(TrainConfig, args=["--init-from", "R"]).init_from == "R"


def test_init_from_refuses_another_task_a_missing_run_and_its_own_folder(
    tmp_path, monkeypatch
) -> None:
    from mvp.rl import runner as runner_module

    train(small(str(tmp_path / "kuka"), task="KukaReach", iterations=1))
    with pytest.raises(CheckpointError, match="--init-from .*kuka: checkpoint is for KukaReach"):
        Runner(small(str(tmp_path / "franka"), init_from=str(tmp_path / "kuka")))
    with monkeypatch.context() as m:  # these two are refused before any env is built
        m.setattr(runner_module, "make_run_env", lambda *a, **k: pytest.fail("env built"))
        with pytest.raises(CheckpointError, match="no checkpoint"):
            Runner(small(str(tmp_path / "franka"), init_from=str(tmp_path / "missing")))
        with pytest.raises(ValueError, match="this run's own folder"):
            kuka = str(tmp_path / "kuka")
            Runner(small(kuka, task="KukaReach", init_from=kuka))
    # This one is found after the env is built: the env is closed on the way out.
    closed = []
    close = PixMCEnv.close
    monkeypatch.setattr(PixMCEnv, "close", lambda env: closed.append(close(env)))
    wider = small(str(tmp_path / "wide"), task="KukaReach", ppo=PPOConfig(hidden=(32,)))
    with pytest.raises(CheckpointError, match="does not fit this model"):
        Runner(dataclasses.replace(wider, init_from=str(tmp_path / "kuka")))
    assert len(closed) == 1


def test_non_finite_loss_stops_and_keeps_checkpoint(tmp_path, monkeypatch) -> None:
    cfg = small(str(tmp_path), iterations=3, checkpoint_every=1)
    runner = Runner(cfg)
    runner.train_iteration()
    runner.save()
    before = (tmp_path / "checkpoint.pt").read_bytes()
    with torch.no_grad():
        runner.model.log_std.fill_(float("nan"))
    with pytest.raises(NonFiniteLossError, match="non-finite"):
        runner.train()
    runner.close()
    assert (tmp_path / "checkpoint.pt").read_bytes() == before


def test_crash_mid_write_keeps_last_checkpoint(tmp_path, monkeypatch) -> None:
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, {"model": {}, "task": "FrankaReach", "iteration": 1}, "ppo")

    def broken_save(obj, f, *a, **k):
        f.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(path, {"model": {}, "task": "FrankaReach", "iteration": 2}, "ppo")
    monkeypatch.undo()
    assert load_checkpoint(path, "ppo")["iteration"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]


def test_bad_checkpoints(tmp_path) -> None:
    (tmp_path / "corrupt").mkdir()
    (tmp_path / "corrupt" / "checkpoint.pt").write_bytes(b"\x80garbage")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(CheckpointError, match="not a readable"):
            load_checkpoint(tmp_path / "corrupt" / "checkpoint.pt", "ppo")
    assert [str(w.message) for w in caught] == []  # our error only, not torch's protocol note
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.pt", "ppo")
    # A checkpoint of another task cannot be resumed into this one.
    train(small(str(tmp_path / "kuka"), task="KukaReach", iterations=1))
    ckpt = load_checkpoint(tmp_path / "kuka" / "checkpoint.pt", "ppo")
    ckpt["config"]["task"] = "FrankaReach"
    save_checkpoint(tmp_path / "kuka" / "checkpoint.pt", ckpt, "ppo")
    with pytest.raises(CheckpointError, match="KukaReach"):
        Runner(TrainConfig(resume=str(tmp_path / "kuka"), iterations=2, progress=False))


def test_unknown_task(tmp_path) -> None:
    with pytest.raises(KeyError, match="FrankaReach"):
        train(small(str(tmp_path), task="FrankaReech"))
    run = tmp_path / "run"
    with pytest.raises(ValueError, match="'colour=true' is not an option of the task; FrankaPick"):
        train(small(str(run), task="FrankaPick", task_options=("colour=true",)))
    assert not run.exists()  # refused before anything is written


def test_eval_writes_result_and_video(tmp_path) -> None:
    train(small(str(tmp_path), iterations=1))
    result = evaluate(str(tmp_path), episodes=4, num_envs=4, video_episodes=1, video_size=64)
    assert result["episodes"] == 4 and result["episodes_per_env"] == 1  # each env's first
    assert 0.0 <= result["success_rate"] <= 1.0
    lo, hi = result["success_ci95"]
    assert lo <= result["success_rate"] <= hi
    assert (tmp_path / "eval.mp4").stat().st_size > 0
    assert json.loads(pathlib.Path(tmp_path / "eval.json").read_text())["task"] == "FrankaReach"
    assert list(result["criteria"]) == ["once"]  # Reach has none of its own
    # One step at the goal is part of ten: `once` is at least the success rate.
    assert result["criteria"]["once"]["rate"] >= result["success_rate"]
    # Each env's one counted episode began at the evaluation's reset: the share of them with
    # the goal in view is what a fresh env of the same seed sees, and the split adds up.
    view = result["in_view_at_reset"]["goal"]
    with PixMCEnv("FrankaReach", 4, obs=("state",), seed=12345) as env:
        env.reset(seed=12345)
        assert view["share"] == env.points_in_view()["goal"].mean()
    parts = [view["in_view"], view["out_of_view"]]
    assert sum(p["episodes"] for p in parts) == 4
    wins = sum(p["episodes"] * (p["success_rate"] or 0) for p in parts)
    assert round(wins) == round(4 * result["success_rate"])


def test_eval_takes_a_later_episodes_view_from_its_own_reset(tmp_path, monkeypatch) -> None:
    # Two counted episodes per env: the second's flag must come from the env's auto-reset, not
    # stay the evaluation's first reset's. A stand-in for the projection says envs 0 and 2 see
    # the goal at the first reset and no env sees it at any later one.
    train(small(str(tmp_path), iterations=1))
    calls: list[int] = []

    def fake_points_in_view(self: PixMCEnv) -> dict[str, np.ndarray]:
        calls.append(1)
        first = len(calls) == 1
        return {"goal": np.array([first and i % 2 == 0 for i in range(self.num_envs)])}

    monkeypatch.setattr(PixMCEnv, "points_in_view", fake_points_in_view)
    result = evaluate(str(tmp_path), episodes=8, num_envs=4, video_episodes=0)
    assert result["episodes"] == 8 and result["episodes_per_env"] == 2
    view = result["in_view_at_reset"]["goal"]
    assert len(calls) >= 2  # looked again after the first episodes ended
    assert view["in_view"]["episodes"] == 2 and view["out_of_view"]["episodes"] == 6
    assert view["share"] == 2 / 8


def test_success_by_view_splits_the_episodes_by_what_they_began_with() -> None:
    out = success_by_view([1, 1, 0, 0, 1], {"goal": [True, True, True, False, False]})
    goal = out["goal"]
    assert goal["share"] == 0.6
    assert goal["in_view"]["episodes"] == 3 and goal["in_view"]["success_rate"] == 2 / 3
    assert goal["out_of_view"]["episodes"] == 2 and goal["out_of_view"]["success_rate"] == 0.5
    assert success_by_view([1], {"goal": [True]})["goal"]["out_of_view"]["success_rate"] is None


def test_eval_sample_draws_actions_seeded_and_keeps_eval_json(tmp_path) -> None:
    train(small(str(tmp_path), iterations=1))
    mean = evaluate(str(tmp_path), episodes=4, num_envs=4, video_episodes=0)
    eval_json = (tmp_path / "eval.json").read_text()
    torch.manual_seed(7)
    before = torch.get_rng_state()
    runs = [
        evaluate(str(tmp_path), episodes=4, num_envs=4, video_episodes=0, sample=True, seed=s)
        for s in (5, 5, 6)
    ]
    assert torch.equal(torch.get_rng_state(), before)  # the caller's generator is left alone
    assert (tmp_path / "eval.json").read_text() == eval_json  # the benchmark's result stays
    assert json.loads((tmp_path / "eval-sampled.json").read_text()) == runs[2]
    assert mean["actions"] == "mean" and runs[0]["actions"] == "sampled"
    timeless = [{k: v for k, v in r.items() if k != "seconds"} for r in runs]
    assert timeless[0] == timeless[1]  # seeded: the same draws
    assert runs[0]["mean_return"] != runs[2]["mean_return"]
    assert runs[0]["mean_return"] != mean["mean_return"]


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.404, abs=1e-3) and hi == pytest.approx(0.596, abs=1e-3)
    assert wilson_interval(0, 200)[0] == 0.0


def test_cli_train_and_eval(tmp_path, capsys) -> None:
    run = str(tmp_path / "run")
    main(
        [
            "train",
            "--task",
            "FrankaReach",
            "--num-envs",
            "4",
            "--iterations",
            "1",
            "--run-dir",
            run,
            "--no-progress",
            "--no-tensorboard",
            "--ppo.num-steps",
            "8",
            "--ppo.epochs",
            "1",
        ]
    )
    assert (
        json.loads(pathlib.Path(os.path.join(run, "summary.json")).read_text())["iterations"] == 1
    )
    main(["eval", "--run", run, "--episodes", "2", "--num-envs", "2", "--video-episodes", "0"])
    assert "success" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["eval", "--run", str(tmp_path / "nothing")])


def test_task_options_on_the_command_line() -> None:
    args = ["--task", "FrankaPick", "--task-options", "object=cylinder", "distractor=colour"]
    cfg = tyro.cli(TrainConfig, args=args)
    assert cfg.task_options == ("object=cylinder", "distractor=colour")
    assert tyro.cli(TrainConfig, args=[]).task_options == ()


def test_two_processes_keep_identical_parameters(tmp_path, torchrun) -> None:
    torchrun(os.path.join(os.path.dirname(__file__), "ddp_worker.py"), str(tmp_path), timeout=120)
    p0 = torch.load(tmp_path / "params_0.pt", weights_only=True)
    p1 = torch.load(tmp_path / "params_1.pt", weights_only=True)
    assert p0.keys() == p1.keys()
    for k in p0:
        torch.testing.assert_close(p0[k], p1[k], rtol=0, atol=0)
    first = torch.load(tmp_path / "initial_0.pt", weights_only=True)
    assert any(not torch.equal(first[k], p0[k]) for k in p0)  # the updates did change them
    # Each rank draws its own exploration noise.
    rng = [torch.load(tmp_path / f"rng_{r}.pt", weights_only=True) for r in (0, 1)]
    assert not torch.equal(rng[0], rng[1])
    # The state and return normalisers merged both ranks' rollouts: 3 iterations x 8 steps x 4
    # envs x 2 ranks.
    assert p0["input.norm.count"].item() == 3 * 8 * 4 * 2
    assert p0["value_norm.count"].item() == 3 * 8 * 4 * 2
    logs = json.loads(pathlib.Path(tmp_path / "ranks.json").read_text())
    assert logs["world_size"] == 2
    assert logs["means"] == {"a": 0.5, "b": 2.0}  # what the logged rows average over ranks
    assert not os.path.exists(tmp_path / "run" / "rank1")  # only rank 0 writes


def test_two_processes_resume_exactly(tmp_path, torchrun, capsys) -> None:
    worker = os.path.join(os.path.dirname(__file__), "ddp_resume_worker.py")
    torchrun(worker, str(tmp_path), timeout=180)
    params = torch.load(tmp_path / "params.pt", weights_only=True)
    # Rank 1's rollout feeds the shared update: without its own envs and generators restored,
    # the resumed parameters would differ from the uninterrupted run's.
    for k, v in params["full"].items():
        torch.testing.assert_close(params["resumed"][k], v, rtol=0, atol=0)
    ckpt = load_checkpoint(tmp_path / "part" / "checkpoint.pt", "ppo")
    assert len(ckpt["ranks"]) == 2 and ckpt["ranks"][0]["rng"]["ppo"].equal(ckpt["rng"]["ppo"])
    assert not ckpt["ranks"][0]["rng"]["torch"].equal(ckpt["ranks"][1]["rng"]["torch"])
    # On another number of processes the resume says it is not an exact continuation.
    Runner(TrainConfig(resume=str(tmp_path / "part"), iterations=4, progress=False)).close()
    assert "generators of 2 process(es) and this run has 1" in capsys.readouterr().out


def test_two_iteration_pixel_run_with_frozen_encoder(tmp_path) -> None:
    cfg = small(
        str(tmp_path), obs="pixels", encoder="vit_tiny_patch16.random", image_size=32, num_envs=4
    )
    runner = Runner(cfg)
    try:
        frozen = [p.clone() for p in runner.encoder.parameters()]
        assert set(runner.storage.obs) == {"features", "proprio"}  # features, not pixels
        assert runner.storage.obs["features"].shape[-1] == runner.encoder.out_dim
        runner.train_iteration()
        runner.train_iteration()
        assert all(
            torch.equal(a, b) for a, b in zip(frozen, runner.encoder.parameters(), strict=True)
        )
        assert runner.model.input.norm.weight.requires_grad
        runner.save()
    finally:
        runner.close()
    result = evaluate(str(tmp_path), episodes=2, num_envs=2, video_episodes=0)
    assert result["episodes"] >= 2


def test_an_asymmetric_critic_reads_the_state_while_the_actor_reads_pixels(tmp_path) -> None:
    ppo = PPOConfig(num_steps=16, epochs=2, num_minibatches=2, critic_obs="state")
    cfg = small(
        str(tmp_path),
        obs="pixels",
        encoder="vit_tiny_patch16.random",
        image_size=32,
        num_envs=4,
        ppo=ppo,
    )
    runner = Runner(cfg)
    try:
        model = runner.model
        assert set(runner.storage.obs) == {"features", "proprio", "state"}
        assert model.critic[0].in_features == runner.env.state_dim  # the critic: the state
        assert model.actor[0].in_features == model.input.out_dim  # the actor: pixels, proprio
        obs = {k: v[0] for k, v in runner.storage.obs.items()}
        changed = dict(obs, state=obs["state"] + 1.0)
        with torch.no_grad():
            a, v = model.act(obs, deterministic=True), model.act(changed, deterministic=True)
        assert torch.equal(a[0], v[0]) and not torch.equal(a[2], v[2])  # same action, new value
        runner.train_iteration()
        runner.save()
    finally:
        runner.close()
    result = evaluate(str(tmp_path), episodes=2, num_envs=2, video_episodes=0)
    assert result["episodes"] >= 2
    with pytest.raises(ValueError, match="--ppo.critic-obs state.*--obs pixels"):
        Runner(small(str(tmp_path / "state"), ppo=ppo))


def test_encoder_compile_is_refused_where_it_cannot_apply(tmp_path) -> None:
    with pytest.raises(ValueError, match="--encoder-compile.*--unfreeze trains them"):
        small(str(tmp_path), obs="pixels", encoder="x", unfreeze=True, encoder_compile=True)
    with pytest.raises(ValueError, match="--encoder-compile is for pixel runs"):
        Runner(small(str(tmp_path / "state"), encoder_compile=True))
    with pytest.raises(ValueError, match="--obs pixels needs --encoder NAME_OR_PATH"):
        Runner(small(str(tmp_path / "pixels"), obs="pixels"))


def test_a_pixel_runs_summary_names_its_encoders_weights_and_precision(tmp_path) -> None:
    cfg = small(
        str(tmp_path), obs="pixels", encoder="vit_tiny_patch16.random", image_size=32, num_envs=4
    )
    summary = train(dataclasses.replace(cfg, iterations=1))
    assert summary["renderer"] == "mujoco"  # the default: MuJoCo's renderer drew the frames
    saved = load_checkpoint(tmp_path / "checkpoint.pt", "ppo")["encoder"]
    assert summary["encoder"] == saved and saved["name"] == "vit_tiny_patch16.random"
    native = bf16_native(torch.device("cpu"))  # dtype auto: bf16 only where the CPU has it
    assert summary["encoder_precision"] == ("bf16" if native else "fp32")
    state = train(small(str(tmp_path / "state"), iterations=1))
    assert state["encoder"] is None and state["encoder_precision"] is None
    assert state["renderer"] is None


def test_unfrozen_encoder_trains_end_to_end_and_reloads(tmp_path) -> None:
    cfg = small(
        str(tmp_path),
        obs="pixels",
        encoder="vit_tiny_patch16.random",
        image_size=32,
        num_envs=2,
        unfreeze=True,
        encoder_dtype="fp32",
        ppo=PPOConfig(num_steps=4, epochs=1, num_minibatches=2),
    )
    runner = Runner(cfg)
    try:
        assert runner.storage.obs["pixels"].dtype == torch.uint8  # images, not features
        before = [p.clone() for p in runner.encoder.vit.parameters()]
        runner.train_iteration()
        changed = [
            not torch.equal(a, b)
            for a, b in zip(before, runner.encoder.vit.parameters(), strict=True)
        ]
        assert any(changed)  # the ViT's weights took the PPO gradients
        runner.save()
        trained = runner.model.state_dict()
    finally:
        runner.close()
    ckpt = load_checkpoint(tmp_path / "checkpoint.pt", "ppo")
    assert ckpt["encoder"]["trained"]
    assert torch.equal(
        ckpt["model"]["input.encoder.vit.pos_embed"], trained["input.encoder.vit.pos_embed"]
    )
    assert evaluate(str(tmp_path), episodes=2, num_envs=2, video_episodes=0)["episodes"] >= 2
    with pytest.raises(ValueError, match="--unfreeze.*--obs pixels"):
        Runner(small(str(tmp_path / "state"), unfreeze=True))
    with pytest.raises(ValueError, match="--encoder-random.*--obs pixels"):
        Runner(small(str(tmp_path / "state2"), encoder_random=True))


def test_a_changed_encoder_file_is_refused_at_eval_and_resume(tmp_path) -> None:
    from mvp.encoders import WeightSpec, load_vit, save_encoder_weights

    spec = WeightSpec("vit_tiny_patch16.mine", "file", {}, 32)
    weights = tmp_path / "encoder.safetensors"
    vit, _, _ = load_vit("vit_tiny_patch16.random", 32, seed=0)
    save_encoder_weights(weights, vit.state_dict(), spec)
    cfg = small(
        str(tmp_path / "run"),
        obs="pixels",
        encoder=str(weights),
        image_size=32,
        num_envs=2,
        iterations=1,
        ppo=PPOConfig(num_steps=4, epochs=1, num_minibatches=1),
    )
    train(cfg)
    saved = load_checkpoint(tmp_path / "run" / "checkpoint.pt", "ppo")["encoder"]
    assert saved["source"] == str(weights) and len(saved["sha256"]) == 64
    assert evaluate(str(tmp_path / "run"), episodes=1, num_envs=1, video_episodes=0)
    other, _, _ = load_vit("vit_tiny_patch16.random", 32, seed=1)
    save_encoder_weights(weights, other.state_dict(), spec)  # the file was overwritten
    with pytest.raises(CheckpointError, match="other weights.*original file"):
        evaluate(str(tmp_path / "run"), episodes=1, num_envs=1, video_episodes=0)
    with pytest.raises(CheckpointError, match="other weights"):
        Runner(TrainConfig(resume=str(tmp_path / "run"), iterations=2, progress=False))


def test_random_encoder_weights_travel_in_the_checkpoint(tmp_path, another_random_draw) -> None:
    run = str(tmp_path / "run")
    cfg = small(
        run,
        obs="pixels",
        encoder="vit_patch8.mae_pixmc_cpu_tiny",
        encoder_random=True,
        image_size=32,
        num_envs=2,
        iterations=1,
        ppo=PPOConfig(num_steps=4, epochs=1, num_minibatches=1),
    )
    train(cfg)
    ckpt = load_checkpoint(os.path.join(run, "checkpoint.pt"), "ppo")
    assert set(ckpt["encoder_weights"]) >= {"vit.pos_embed", "norm.weight"}
    another_random_draw()
    # Evaluation and --resume use the weights trained on, not a new draw of the seed.
    assert evaluate(run, episodes=1, num_envs=1, video_episodes=0)["episodes"] >= 1
    Runner(TrainConfig(resume=run, iterations=2, progress=False)).close()
    # A checkpoint without them (made before they were kept) is still checked, and refused.
    del ckpt["encoder_weights"]
    save_checkpoint(os.path.join(run, "checkpoint.pt"), ckpt, "ppo")
    with pytest.raises(CheckpointError, match="other weights"):
        evaluate(run, episodes=1, num_envs=1, video_episodes=0)


def test_loaded_encoder_weights_are_not_copied_into_the_checkpoint(tmp_path) -> None:
    from mvp.encoders import load_encoder
    from mvp.encoders.identity import random_encoder_weights

    assert random_encoder_weights(load_encoder("vit_patch8.mae_pixmc_cpu_tiny")) is None
    drawn = load_encoder("vit_patch8.mae_pixmc_cpu_tiny", random_weights=True)
    assert random_encoder_weights(drawn) is not None
    assert random_encoder_weights(drawn.unfreeze()) is None  # in the model's state already


def test_minibatches_of_one_sample_are_refused(tmp_path) -> None:
    with pytest.raises(ValueError, match="fewer than 2 samples per minibatch"):
        Runner(small(str(tmp_path), num_envs=1, ppo=PPOConfig(num_steps=4, num_minibatches=4)))


def test_normalize_obs_needs_state(tmp_path) -> None:
    with pytest.raises(ValueError, match="needs --obs state"):
        Runner(small(str(tmp_path), obs="pixels", encoder="x", ppo=PPOConfig(normalize_obs=True)))


def test_pixels_without_encoder_is_an_error(tmp_path) -> None:
    with pytest.raises(ValueError, match="--encoder"):
        Runner(small(str(tmp_path), obs="pixels"))


def test_rollout_runs_the_policy_on_one_thread_and_restores_the_count(
    tmp_path, monkeypatch
) -> None:
    from mvp.rl import runner as runner_module

    seen: list[int] = []
    runner = Runner(small(str(tmp_path), iterations=1))
    act = runner.model.act

    def spy(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return act(*args, **kwargs)

    monkeypatch.setattr(runner.model, "act", spy)
    before = torch.get_num_threads()
    try:
        runner.rollout()
    finally:
        runner.close()
    assert set(seen) == {1} and torch.get_num_threads() == before
    with runner_module.torch_threads(0):  # 0 leaves the count alone
        assert torch.get_num_threads() == before


def test_command_line_flags_reach_what_they_configure(tmp_path, capsys) -> None:
    """One learning rate: `--learning-rate` (else the task preset) is Adam's initial rate; there
    is no second copy under --ppo, and the config is not rewritten after parsing."""
    with pytest.raises(SystemExit):
        tyro.cli(TrainConfig, args=["--help"])
    help_text = capsys.readouterr().out
    assert "--learning-rate" in help_text and "--ppo.learning-rate" not in help_text
    args = ["--task", "KukaReach", "--num-envs", "8", "--iterations", "3", "--no-progress"]
    args += ["--ppo.num-steps", "16", "--ppo.clip-coef", "0.2", "--run-dir", str(tmp_path / "a")]
    cfg = tyro.cli(TrainConfig, args=[*args, "--learning-rate", "3e-4"])
    runner = Runner(cfg)
    try:
        assert runner.ppo.optimizer.param_groups[0]["lr"] == runner.ppo.base_lr == 3e-4
        assert runner.env.num_envs == 8 and runner.env.task.name == "KukaReach"
        assert runner.ppo.cfg.clip_coef == 0.2 and runner.storage.num_steps == 16
        assert runner.cfg.total_iterations == 3 and runner.cfg == cfg  # nothing rewritten
    finally:
        runner.close()
    preset = Runner(tyro.cli(TrainConfig, args=[*args[:-2], "--run-dir", str(tmp_path / "b")]))
    try:
        assert preset.ppo.base_lr == 1.5e-3 and preset.cfg.learning_rate == 0.0  # KukaReach's
    finally:
        preset.close()


def test_a_fresh_run_starts_the_same_whatever_the_thread_count(tmp_path) -> None:
    starts = []
    for threads in (1, 2):
        before = torch.get_num_threads()
        torch.set_num_threads(threads)
        try:
            runner = Runner(small(str(tmp_path / f"t{threads}")))
        finally:
            torch.set_num_threads(before)
        starts.append(runner.model.state_dict())
        runner.close()
    assert all(torch.equal(starts[0][k], starts[1][k]) for k in starts[0])


def test_an_encoder_file_is_stored_absolute(tmp_path, monkeypatch) -> None:
    (tmp_path / "enc.safetensors").write_bytes(b"")
    monkeypatch.chdir(tmp_path)
    cfg = TrainConfig(obs="pixels", encoder="enc.safetensors", encoder_path="enc.safetensors")
    assert cfg.encoder == cfg.encoder_path == str(tmp_path / "enc.safetensors")
    assert TrainConfig(obs="pixels", encoder="vit_patch8.mae_pixmc_cpu_tiny").encoder == (
        "vit_patch8.mae_pixmc_cpu_tiny"
    )


def test_eval_under_test_time_options_and_the_papers_variants(tmp_path, capsys) -> None:
    """The paper's generalisation test: a policy trained on the plain task, evaluated with a
    distractor or another object; options that change the rules, spaces or robot are refused."""
    run = tmp_path / "pick"
    train(small(str(run), task="FrankaPick", num_envs=4, iterations=1))
    few = ["--episodes", "2", "--num-envs", "2", "--video-episodes", "0"]
    main(["eval", "--run", str(run), *few, "--task-options", "distractor=colour"])
    result = json.loads((run / "eval-distractor-colour.json").read_text())
    assert result["test_options"] == ["distractor=colour"] and result["task_options"] == []
    assert result["episodes"] == 2 and not (run / "eval.json").exists()
    assert "at test time: distractor=colour" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["eval", "--run", str(run), *few, "--task-options", "held_reward=true"])
    err = capsys.readouterr().err
    assert "held_reward cannot change at evaluation" in err
    assert "test-time options of FrankaPick: object, distractor, mesh_scale" in err
    main(["eval", "--run", str(run), *few, "--variants", "none", "size"])
    table = json.loads((run / "variants.json").read_text())
    assert [r["variant"] for r in table] == ["none", "size"]
    assert table[1]["options"] == ["distractor=size"] and 0.0 <= table[1]["success_rate"] <= 1.0
    assert (run / "eval-none.json").exists() and (run / "eval-size.json").exists()
    assert (run / "variants.png").read_bytes()[:4] == b"\x89PNG"
    assert "| size | distractor=size | " in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["eval", "--run", str(run), *few, "--variants", "glare"])
    assert "FrankaPick has no variant glare; its variants: none, colour" in capsys.readouterr().err
