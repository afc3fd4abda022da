"""The imitation track: demos collected, read back in robomimic's layout, continued after a
kill; behaviour cloning from cached frozen features and from state; closed-loop evaluation
through `mvp eval`'s code; bad input refused with advice."""

from __future__ import annotations

import json
import os
import pathlib

import h5py
import numpy as np
import pytest
import torch

from mvp.cli import main
from mvp.errors import UserError
from mvp.imitation import bc
from mvp.imitation.bc import BCConfig, cached_features, encoder_key
from mvp.imitation.demos import DemoError, collect, read_demos

ENCODER = "vit_patch8.mae_pixmc_cpu_tiny"  # the package's own released weights: offline


@pytest.fixture(scope="module")
def reach_demos(tmp_path_factory: pytest.TempPathFactory) -> str:
    out = str(tmp_path_factory.mktemp("demos") / "reach")
    collect("FrankaReach", 6, out, image_size=32, num_envs=3, progress=False)
    return out


def test_demo_file_has_robomimics_layout(reach_demos: str) -> None:
    paths = sorted(os.listdir(reach_demos))
    assert paths[:2] == ["demos-00000.hdf5", "demos-00001.hdf5"]
    with h5py.File(os.path.join(reach_demos, "demos-00001.hdf5"), "r") as f:
        data = f["data"]
        names = sorted(data)
        assert names == ["demo_3", "demo_4", "demo_5"]  # global names over the shards
        total = 0
        for name in names:
            g = data[name]
            t = int(g.attrs["num_samples"])
            total += t
            assert g["actions"].shape == (t, 8) and g["actions"].dtype == np.float32
            assert g["rewards"].shape == (t,) and g["dones"][-1] == 1 and g["dones"][:-1].sum() == 0
            assert g["obs/wrist_image"].shape == (t, 32, 32, 3)
            assert g["obs/wrist_image"].dtype == np.uint8
            assert g["obs/proprio"].shape == (t, 18) and g["obs/state"].shape[0] == t
            assert np.abs(g["actions"][()]).max() <= 1.0
        assert data.attrs["total"] == total
        args = json.loads(data.attrs["env_args"])
        assert args["env_name"] == "FrankaReach" and args["env_kwargs"]["task_version"] == 1
        masks = {k: sorted(x.decode() for x in f[f"mask/{k}"][()]) for k in f["mask"]}
        assert sorted(masks["successful"] + masks["failed"]) == names
    demos = read_demos(reach_demos)
    assert len(demos.episodes) == 6 and demos.image_size == 32
    assert all(e.success for e in demos.episodes)  # the Reach solver succeeds


def test_killed_collection_continues_with_the_episodes_it_would_have_had(tmp_path) -> None:
    whole, cut = str(tmp_path / "whole"), str(tmp_path / "cut")
    kw = dict(pixels=False, num_envs=2, progress=False)
    collect("FrankaReach", 4, whole, **kw)
    collect("FrankaReach", 2, cut, **kw)  # as if killed after its first shard
    # A shard half-written by a killed process: a temporary file, never a shard.
    with open(os.path.join(cut, ".demos-00001.hdf5.999999.0.tmp"), "wb") as f:
        f.write(b"\x89HDF partial")
    result = collect("FrankaReach", 4, cut, **kw)
    assert result["collected"] == 2 and result["episodes"] == 4
    a, b = read_demos(whole), read_demos(cut)
    for x, y in zip(a.episodes, b.episodes, strict=True):
        np.testing.assert_array_equal(x.actions, y.actions)
        np.testing.assert_array_equal(x.obs["state"], y.obs["state"])
    assert collect("FrankaReach", 3, cut, **kw)["collected"] == 0


def test_collect_refuses_a_folder_of_another_setup(tmp_path) -> None:
    out = str(tmp_path / "d")
    collect("FrankaReach", 1, out, pixels=False, num_envs=1, progress=False)
    with pytest.raises(DemoError, match="another setup"):
        collect("KukaReach", 2, out, pixels=False, num_envs=1, progress=False)
    with pytest.raises(DemoError, match="another setup"):
        collect("FrankaReach", 2, out, version=0, pixels=False, num_envs=1, progress=False)


def _state_run(run_dir: pathlib.Path, **kw) -> str:
    """A 1-iteration PPO run: an expert in name only, but a real run folder and policy."""
    from mvp.rl.config import TrainConfig
    from mvp.rl.ppo import PPOConfig
    from mvp.rl.runner import train

    base = dict(task="FrankaReach", num_envs=4, iterations=1, run_dir=str(run_dir))
    ppo = PPOConfig(num_steps=8, epochs=1, num_minibatches=1)
    train(TrainConfig(**{**base, **kw}, progress=False, tensorboard=False, ppo=ppo))
    return str(run_dir)


def test_an_expert_run_demonstrates_with_its_mean_action(tmp_path) -> None:
    from mvp.rl.build import build_model
    from mvp.rl.config import config_from_dict
    from mvp.runs.checkpoint import load_checkpoint

    run = _state_run(tmp_path / "expert")
    out = str(tmp_path / "d")
    result = collect("FrankaReach", 2, out, pixels=False, num_envs=2, progress=False, expert=run)
    assert result["episodes"] == 2
    _, meta, _ = read_header_of(out)
    assert meta["demonstrator"] == f"ppo:{os.path.abspath(run)}@1"
    # The stored actions are the policy's mean action on the stored state, clipped.
    ckpt = load_checkpoint(os.path.join(run, "checkpoint.pt"), "ppo")
    from mvp.envs import PixMCEnv

    with PixMCEnv("FrankaReach", 1, obs=("state",)) as env:
        model, _ = build_model(config_from_dict(ckpt["config"]), env)
    model.load_state_dict(ckpt["model"])
    model.eval()
    ep = read_demos(out).episodes[0]
    with torch.no_grad():
        mean = model.act({"state": torch.from_numpy(ep.obs["state"])}, deterministic=True)[0]
    np.testing.assert_allclose(ep.actions, mean.clamp(-1, 1).numpy(), atol=1e-6)
    assert not np.allclose(ep.actions, read_demos(_solver_demos(tmp_path)).episodes[0].actions)
    # One folder, one demonstrator: the solver's demos do not go where the expert's are.
    with pytest.raises(DemoError, match="another demonstrator"):
        collect("FrankaReach", 3, out, pixels=False, num_envs=1, progress=False)


def _solver_demos(tmp_path: pathlib.Path) -> str:
    out = str(tmp_path / "solver")
    collect("FrankaReach", 1, out, pixels=False, num_envs=1, progress=False)
    return out


def read_header_of(folder: str):
    from mvp.imitation.demos import read_header, shard_paths

    return read_header(shard_paths(folder)[0])


def test_an_expert_of_another_task_or_from_pixels_is_refused(tmp_path) -> None:
    run = _state_run(tmp_path / "expert")
    with pytest.raises(DemoError, match="trained on FrankaReach-v1 .* not KukaReach-v1"):
        collect("KukaReach", 1, str(tmp_path / "a"), pixels=False, progress=False, expert=run)
    with pytest.raises(DemoError, match="not FrankaReach-v0"):
        collect("FrankaReach", 1, str(tmp_path / "b"), version=0, progress=False, expert=run)
    pix = _state_run(tmp_path / "pix", obs="pixels", image_size=32, encoder=ENCODER)
    with pytest.raises(DemoError, match="an expert must be an oracle-state run"):
        collect("FrankaReach", 1, str(tmp_path / "c"), progress=False, expert=pix)
    with pytest.raises(DemoError, match="--expert .*no checkpoint at .*mvp train --task"):
        collect("FrankaReach", 1, str(tmp_path / "d"), progress=False, expert=str(tmp_path / "x"))


def test_bad_demo_folders_are_explained(tmp_path) -> None:
    with pytest.raises(DemoError, match="no demo folder"):
        read_demos(str(tmp_path / "missing"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(DemoError, match="holds no demo shards"):
        read_demos(str(tmp_path / "empty"))
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "demos-00000.hdf5").write_bytes(b"not an hdf5 file")
    with pytest.raises(DemoError, match="not a readable mvp demo shard"):
        read_demos(str(tmp_path / "bad"))


def test_state_demos_cannot_train_a_pixel_policy(tmp_path) -> None:
    out = str(tmp_path / "d")
    collect("FrankaReach", 2, out, pixels=False, num_envs=2, progress=False)
    cfg = BCConfig(
        demos=out,
        obs="pixels",
        encoder=ENCODER,
        run_dir=str(tmp_path / "r"),
        steps=2,
        val_episodes=0,
        progress=False,
        tensorboard=False,
    )
    with pytest.raises(DemoError, match="wrist_image"):
        bc.train(cfg)


def test_encoder_that_does_not_fit_the_images_is_refused(tmp_path) -> None:
    out = str(tmp_path / "d")
    collect("FrankaReach", 2, out, image_size=36, num_envs=2, progress=False)
    cfg = BCConfig(
        demos=out,
        encoder=ENCODER,
        run_dir=str(tmp_path / "r"),
        steps=2,
        val_episodes=0,
        progress=False,
        tensorboard=False,
    )
    with pytest.raises(DemoError, match="36 is not a multiple of the patch size 8"):
        bc.train(cfg)


def test_too_few_demos_for_the_split_is_refused(reach_demos: str, tmp_path) -> None:
    cfg = BCConfig(
        demos=reach_demos,
        obs="state",
        episodes=5,
        val_episodes=2,
        run_dir=str(tmp_path / "r"),
        progress=False,
    )
    with pytest.raises(DemoError, match="collect at least 7"):
        bc.train(cfg)


def test_feature_cache_is_keyed_by_the_encoders_weights(reach_demos: str, monkeypatch) -> None:
    from mvp.encoders import load_encoder

    demos = read_demos(reach_demos, keys=("wrist_image",))
    enc = load_encoder(ENCODER, image_size=32, dtype="fp32")
    first = cached_features(demos, enc)
    assert [len(f) for f in first] == [len(e.actions) for e in demos.episodes]
    np.testing.assert_allclose(
        first[4][:3],
        enc(torch.from_numpy(demos.episodes[4].obs["wrist_image"][:3]).permute(0, 3, 1, 2)),
        atol=1e-5,
    )
    # Reused: the second call does not run the encoder.
    monkeypatch.setattr(type(enc), "forward", lambda *a: pytest.fail("features recomputed"))
    again = cached_features(demos, enc)
    for x, y in zip(first, again, strict=True):
        np.testing.assert_array_equal(x, y)
    monkeypatch.undo()
    # Other weights under the same architecture: another cache entry, other features.
    other = load_encoder(ENCODER, image_size=32, dtype="fp32", random_weights=True, seed=3)
    assert encoder_key(other, 32) != encoder_key(enc, 32)
    fresh = cached_features(demos, other)
    assert not np.allclose(fresh[0], first[0])
    assert len(os.listdir(os.path.join(reach_demos, "features"))) >= 2
    # The same weights in another precision: another entry, named by the resolved precision.
    bf16 = load_encoder(ENCODER, image_size=32, dtype="bf16")
    assert encoder_key(bf16, 32) == encoder_key(enc, 32).replace("-fp32-", "-bf16-")
    # Another readout of the same weights: another entry (the CLS token keeps the plain key).
    mean = load_encoder(ENCODER, image_size=32, dtype="fp32", readout="mean")
    assert encoder_key(mean, 32) == encoder_key(enc, 32) + "-mean"


def test_collect_train_eval_loop_from_pixels(reach_demos: str, tmp_path, capsys) -> None:
    run = str(tmp_path / "bc")
    main(
        [
            "bc",
            "train",
            "--demos",
            reach_demos,
            "--obs",
            "pixels",
            "--encoder",
            ENCODER,
            "--steps",
            "40",
            "--eval-every",
            "20",
            "--val-episodes",
            "1",
            "--run-dir",
            run,
            "--no-progress",
            "--no-tensorboard",
        ]
    )
    summary = json.loads(pathlib.Path(os.path.join(run, "summary.json")).read_text())
    assert summary["train_episodes"] == 5 and summary["val_episodes"] == 1
    assert np.isfinite(summary["val_loss"]) and summary["steps"] == 40
    rows = [json.loads(x) for x in pathlib.Path(run, "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [20, 40] and rows[-1]["train_loss"] < rows[0]["train_loss"]
    capsys.readouterr()
    main(
        ["bc", "eval", "--run", run, "--episodes", "2", "--num-envs", "2", "--video-episodes", "1"]
    )
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("FrankaReach-v1 (mean actions): success ")
    result = json.loads(pathlib.Path(os.path.join(run, "eval.json")).read_text())
    assert result["episodes"] == 2 and result["task_version"] == 1 and "once" in result["criteria"]
    assert result["step"] == 40 and result["demos"] == 5
    assert os.path.getsize(os.path.join(run, "eval.mp4")) > 0


def test_state_bc_learns_the_demos_and_evaluates_under_variants(tmp_path, capsys) -> None:
    demos = str(tmp_path / "pick")
    collect("FrankaPick", 3, demos, pixels=False, num_envs=3, progress=False)
    run = str(tmp_path / "bc")
    out = bc.train(
        BCConfig(
            demos=demos,
            obs="state",
            steps=300,
            eval_every=150,
            val_episodes=1,
            run_dir=run,
            progress=False,
            tensorboard=False,
        )
    )
    # An untrained head outputs ~0; the fit explains most of the actions' squared size.
    actions = np.concatenate([e.actions for e in read_demos(demos).episodes[:2]])
    assert out["train_loss"] < 0.5 * float((actions**2).sum(-1).mean())
    main(
        [
            "bc",
            "eval",
            "--run",
            run,
            "--episodes",
            "1",
            "--num-envs",
            "1",
            "--video-episodes",
            "0",
            "--variants",
            "none",
            "colour",
        ]
    )
    table = json.loads(pathlib.Path(os.path.join(run, "variants.json")).read_text())
    assert [r["variant"] for r in table] == ["none", "colour"]
    assert os.path.isfile(os.path.join(run, "variants.png"))
    with pytest.raises(SystemExit):  # an option that changes the task's rules: refused
        main(["bc", "eval", "--run", run, "--episodes", "1", "--task-options", "held_reward=true"])


def test_bc_eval_uses_the_random_encoder_weights_trained_on(
    reach_demos: str, tmp_path, another_random_draw, capsys
) -> None:
    run = str(tmp_path / "bc")
    cfg = BCConfig(
        demos=reach_demos,
        encoder=ENCODER,
        encoder_random=True,
        steps=4,
        eval_every=4,
        val_episodes=1,
        run_dir=run,
        progress=False,
        tensorboard=False,
    )
    bc.train(cfg)
    another_random_draw()
    main(
        ["bc", "eval", "--run", run, "--episodes", "1", "--num-envs", "1", "--video-episodes", "0"]
    )
    assert "success" in capsys.readouterr().out.splitlines()[-1]


def test_bc_run_folder_is_not_overwritten(reach_demos: str, tmp_path) -> None:
    cfg = dict(
        demos=reach_demos,
        obs="state",
        steps=2,
        eval_every=1,
        val_episodes=0,
        run_dir=str(tmp_path / "r"),
        progress=False,
        tensorboard=False,
    )
    bc.train(BCConfig(**cfg))
    with pytest.raises(UserError, match="already holds a run"):
        bc.train(BCConfig(**cfg))


def test_bc_flags_checked_before_anything_runs() -> None:
    with pytest.raises(ValueError, match="needs --encoder"):
        BCConfig(demos="d", obs="pixels")
    with pytest.raises(ValueError, match="--encoder is for --obs pixels"):
        BCConfig(demos="d", obs="state", encoder=ENCODER)
    with pytest.raises(ValueError, match="steps"):
        BCConfig(demos="d", obs="state", steps=0)


def test_encoder_flags_on_a_state_run_are_refused() -> None:
    for flags, name in (
        ({"encoder_compile": True}, "--encoder-compile"),
        ({"encoder_readout": "mean"}, "--encoder-readout"),
    ):
        with pytest.raises(ValueError, match=f"{name} is for pixel runs"):
            BCConfig(demos="demos", obs="state", **flags)
