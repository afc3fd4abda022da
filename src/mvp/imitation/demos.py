"""Demonstrations from the scripted solvers (or from a trained oracle-state PPO policy),
stored in robomimic's HDF5 layout.

A demo folder holds shards, each one batch of episodes collected together and each a complete
robomimic dataset file (https://robomimic.github.io/docs/datasets/overview.html):

    DIR/demos-00000.hdf5, demos-00001.hdf5, ...
        data/                          attrs: total (samples), env_args (JSON: task, version,
                                       options, image size), mvp (JSON: what collected it)
        data/demo_<k>/                 attrs: num_samples, success, terminated, seed
            actions        (T, A) float32   the demonstrator's actions, clipped to [-1, 1]
            rewards        (T,)   float32
            dones          (T,)   uint8     1 at the episode's last step
            obs/proprio    (T, P) float32
            obs/state      (T, S) float32   oracle state (proprio + task features)
            obs/wrist_image (T, H, W, 3) uint8, when pixels were collected
        mask/successful, mask/failed   demo names (robomimic's filter keys)

robomimic's layout was chosen over LeRobot's: it is one self-describing HDF5 file per shard,
read by h5py alone (LeRobot's format needs the `lerobot` and `datasets` packages and stores
images as videos, which a frozen-encoder cache would decode again). `next_obs` and `states`
(MuJoCo simulator states, for replay) are not stored: behaviour cloning reads `obs`, `actions`
and `dones`; robomimic loads `next_obs` only when a config asks for it. Demo names are global
over a folder's shards (demo_0 ... demo_<N-1>), so the shards merge into one robomimic file by
copying their `data/demo_*` groups.

Demonstrators. The scripted solvers (the default) succeed on every task, but they act on what
no observation holds (their planned configuration, the servo targets, phase timers), so their
actions are not a function of the observation and a memoryless policy clones them poorly
(docs/notes/bc-ranking.md). An expert, `expert=RUN_DIR`, is a trained oracle-state PPO run of
the same task, version and options acting with its mean action: its actions are a function of
the state by construction. A folder's shards all come from one demonstrator (`mvp` attrs:
`demonstrator`).

Interrupt-safe: each shard is written to a temporary file and renamed when complete, so a killed
collection keeps every finished shard, and `collect` run again on the folder collects only the
episodes still missing (shard k is always reset with seed `seed + k`, so a continued collection
gives the episodes an uninterrupted one would have).
"""

from __future__ import annotations

import glob
import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mvp.envs import VERSION, PixMCEnv, make_task
from mvp.envs.core import IMAGE_SIZE
from mvp.envs.scripted import make_solver
from mvp.envs.tasks import parse_task_options
from mvp.errors import UserError
from mvp.files import write_atomic_path
from mvp.rl.build import build_model, model_obs
from mvp.rl.config import config_from_dict
from mvp.runs.checkpoint import CheckpointError
from mvp.runs.folder import read_checkpoint
from mvp.runs.lock import writes_folder

SHARD = "demos-{:05d}.hdf5"
IMAGE_KEY = "wrist_image"
FORMAT = "mvp-demos/robomimic-hdf5/1"


class DemoError(UserError, ValueError):
    """A demo folder that is missing, empty, corrupt, or of another task, version or setup."""


def _h5py() -> Any:
    try:
        import h5py  # optional at import time; only the shards need it
    except ImportError as err:  # a dependency; only a broken install lacks it
        raise DemoError("demos need h5py: pip install h5py") from err
    return h5py


@dataclass
class Episode:
    """One demonstration in memory."""

    actions: np.ndarray
    rewards: np.ndarray
    obs: dict[str, np.ndarray]
    success: bool
    terminated: bool
    seed: int


def env_args(task_id: str, version: int, options: Sequence[str], image_size: int | None) -> dict:
    """What a demo file records of the env that made it (robomimic's `env_args`)."""
    return {
        "env_name": task_id,
        "type": "mvp",
        "env_kwargs": {
            "task_version": version,
            "task_options": list(options),
            "image_size": image_size,
        },
    }


def write_shard(path: str, episodes: Sequence[Episode], first: int, args: dict, meta: dict) -> None:
    """Write `episodes` (demo names from `first`) as one robomimic file at `path`, atomically."""
    h5py = _h5py()

    def write(tmp: str) -> None:
        with h5py.File(tmp, "w") as h5:
            data = h5.create_group("data")
            data.attrs["total"] = int(sum(len(e.actions) for e in episodes))
            data.attrs["env_args"] = json.dumps(args)
            data.attrs["mvp"] = json.dumps({**meta, "format": FORMAT})
            names: dict[bool, list[str]] = {True: [], False: []}
            for k, e in enumerate(episodes):
                name = f"demo_{first + k}"
                g = data.create_group(name)
                g.attrs.update(
                    num_samples=len(e.actions),
                    success=bool(e.success),
                    terminated=bool(e.terminated),
                    seed=int(e.seed),
                )
                g.create_dataset("actions", data=e.actions.astype(np.float32))
                g.create_dataset("rewards", data=e.rewards.astype(np.float32))
                dones = np.zeros(len(e.actions), dtype=np.uint8)
                dones[-1] = 1
                g.create_dataset("dones", data=dones)
                for key, value in e.obs.items():
                    kwargs = (
                        {"compression": "gzip", "compression_opts": 4} if key == IMAGE_KEY else {}
                    )
                    g.create_dataset(f"obs/{key}", data=value, **kwargs)
                names[bool(e.success)].append(name)
            for key, ok in (("successful", True), ("failed", False)):
                h5.create_dataset(f"mask/{key}", data=np.array(names[ok], dtype="S"))

    write_atomic_path(path, write)


def shard_paths(folder: str) -> list[str]:
    return sorted(glob.glob(os.path.join(folder, SHARD.replace("{:05d}", "[0-9]" * 5))))


@dataclass
class DemoSet:
    """A demo folder read into memory (the frames as uint8), episodes in demo-name order."""

    folder: str
    task: str
    task_version: int
    task_options: tuple[str, ...]
    image_size: int | None
    episodes: list[Episode]
    shards: list[dict[str, Any]]
    """Per shard: path, uid (changes when a shard is rewritten) and its episodes' count."""

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return tuple(self.episodes[0].obs) if self.episodes else ()


def read_header(path: str) -> tuple[dict, dict, int]:
    """(env_args, mvp metadata, episode count) of one shard, with a clear error for a file that
    is not one."""
    h5py = _h5py()
    try:
        with h5py.File(path, "r") as h5:
            data = h5["data"]
            return json.loads(data.attrs["env_args"]), json.loads(data.attrs["mvp"]), len(data)
    except (OSError, KeyError, ValueError) as err:
        raise DemoError(
            f"{path} is not a readable mvp demo shard ({type(err).__name__}: {err}); delete it "
            "and run `mvp demos collect` on the folder again to collect its episodes anew"
        ) from err


def held_episodes(folder: str) -> int:
    """Episodes a demo folder holds, from its shards' headers (0 for a missing folder)."""
    return sum(read_header(path)[2] for path in shard_paths(folder))


def read_demos(folder: str, keys: Sequence[str] | None = None) -> DemoSet:
    """Every episode of a demo folder (`keys`: the observations to load; None: all)."""
    h5py = _h5py()
    if not os.path.isdir(folder):
        raise DemoError(f"no demo folder at {folder}; make one with `mvp demos collect --out DIR`")
    paths = shard_paths(folder)
    if not paths:
        raise DemoError(
            f"{folder} holds no demo shards ({SHARD.format(0)}, ...); collect demos into it with "
            f"`mvp demos collect --task TASK --episodes N --out {folder}`"
        )
    episodes: list[Episode] = []
    shards: list[dict[str, Any]] = []
    first: tuple | None = None
    for path in paths:
        args, meta, _ = read_header(path)
        kwargs = args["env_kwargs"]
        ident = (
            args["env_name"],
            kwargs["task_version"],
            tuple(kwargs["task_options"]),
            kwargs["image_size"],
        )
        if first is None:
            first = ident
        elif ident != first:
            raise DemoError(
                f"{path} holds demos of {_describe(ident)}, the folder's first shard of "
                f"{_describe(first)}: a demo folder holds one task setup"
            )
        with h5py.File(path, "r") as h5:
            data = h5["data"]
            names = _demo_names(data)
            for name in names:
                g = data[name]
                want = list(g["obs"]) if keys is None else list(keys)
                missing = [k for k in want if k not in g["obs"]]
                if missing:
                    raise DemoError(
                        f"{path}:{name} has no {', '.join(missing)} observations (it holds "
                        f"{', '.join(g['obs'])}); collect pixels with `mvp demos collect "
                        "--pixels` (the default)"
                    )
                episodes.append(
                    Episode(
                        actions=g["actions"][()],
                        rewards=g["rewards"][()],
                        obs={k: g["obs"][k][()] for k in want},
                        success=bool(g.attrs["success"]),
                        terminated=bool(g.attrs["terminated"]),
                        seed=int(g.attrs["seed"]),
                    )
                )
            shards.append({"path": path, "uid": meta["uid"], "episodes": len(names)})
    assert first is not None
    return DemoSet(folder, first[0], first[1], first[2], first[3], episodes, shards)


def _demo_names(data: Any) -> list[str]:
    """A shard's demo groups in episode order (demo_2 before demo_10)."""
    return sorted(data, key=lambda n: int(n.split("_")[1]))


def shard_frames(path: str) -> list[np.ndarray]:
    """The wrist-camera frames (T, H, W, 3) of each episode of one shard, in episode order: what
    a feature cache computes from without loading the folder's images all at once."""
    with _h5py().File(path, "r") as h5:
        data = h5["data"]
        return [data[name]["obs"][IMAGE_KEY][()] for name in _demo_names(data)]


def _describe(ident: tuple) -> str:
    task, version, options, size = ident
    opts = f" {' '.join(options)}" if options else ""
    return f"{task}-v{version}{opts} at {size} px" if size else f"{task}-v{version}{opts}"


@writes_folder("out", "mvp demos collect")
def collect(
    task: str,
    episodes: int,
    out: str,
    *,
    version: int | None = None,
    options: Sequence[str] = (),
    pixels: bool = True,
    image_size: int = IMAGE_SIZE,
    num_envs: int = 16,
    seed: int = 0,
    visual: str = "fast",
    progress: bool = True,
    expert: str | None = None,
) -> dict[str, Any]:
    """Collect `episodes` episodes of the scripted solver (or of the `expert` run's policy) into
    the folder `out` (see the module docstring); a folder that holds some already gets only the
    missing ones, and one that holds demos of another setup or demonstrator is refused. Returns
    a summary (episodes, successes, seconds).
    One process writes the folder at a time (mvp.runs.lock)."""

    version = VERSION if version is None else version
    task_obj = make_task(task, version, **parse_task_options(task, options))
    size = image_size if pixels else None
    args = env_args(task_obj.name, version, options, size)
    demonstrator = Expert(expert, task_obj.name, version, options) if expert else None
    who = demonstrator.name if demonstrator else SOLVER
    os.makedirs(out, exist_ok=True)
    have = 0
    paths = shard_paths(out)
    for k, path in enumerate(paths):
        if path != os.path.join(out, SHARD.format(k)):
            raise DemoError(
                f"{out} misses shard {SHARD.format(k)} (it holds {path}); use a new --out"
            )
        found, found_meta, count = read_header(path)
        have += count
        if found != args:
            raise DemoError(
                f"{out} holds demos of another setup ({path}: {found['env_name']}-v"
                f"{found['env_kwargs']['task_version']} {found['env_kwargs']}); collecting "
                f"{args['env_name']}-v{version} {args['env_kwargs']} there would mix them: use "
                "a new --out"
            )
        if found_meta.get("demonstrator", SOLVER) != who:
            raise DemoError(
                f"{out} holds demos of another demonstrator ({path}: "
                f"{found_meta.get('demonstrator', SOLVER)}); collecting {who}'s there would mix "
                "them: use a new --out"
            )
    start, successes, collected = time.perf_counter(), 0, 0
    bar = None
    if progress:
        from tqdm import tqdm  # only with a progress bar

        bar = tqdm(total=episodes, initial=min(have, episodes), unit="episode", desc=task_obj.id)
    obs_keys = ("pixels", "proprio", "state") if pixels else ("proprio", "state")
    shard = len(paths)
    while have < episodes:
        n = min(num_envs, episodes - have)
        with PixMCEnv(
            task_obj, n, obs=obs_keys, image_size=image_size, seed=seed + shard, visual=visual
        ) as env:
            if demonstrator:
                act = demonstrator.actor(env)
            else:
                solver = make_solver(env)  # it reads the env's true state, not the observation
                act = lambda obs, solver=solver: solver.act()  # noqa: E731
            batch = _collect_batch(env, act, seed + shard)
        meta = {
            "uid": f"{time.time_ns():x}-{os.getpid()}",
            "demonstrator": who,
            "seed": seed + shard,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        write_shard(os.path.join(out, SHARD.format(shard)), batch, have, args, meta)
        shard += 1
        have += n
        collected += n
        successes += sum(e.success for e in batch)
        if bar is not None:
            bar.update(n)
    if bar is not None:
        bar.close()
    return {
        "task": task_obj.id,
        "episodes": have,
        "collected": collected,
        "successes": successes,
        "seconds": time.perf_counter() - start,
    }


SOLVER = "mvp.envs.scripted"
"""The `demonstrator` of scripted-solver demos (and of shards from before it was recorded)."""


class Expert:
    """A trained oracle-state PPO run as a demonstrator: its deterministic (mean) action."""

    def __init__(self, run_dir: str, task: str, version: int, options: Sequence[str]):

        try:
            self.ckpt = read_checkpoint(run_dir, "ppo")
        except CheckpointError as err:
            raise DemoError(
                f"--expert {run_dir}: {err}; give the folder of a trained oracle-state run "
                f"(mvp train --task {task} --obs state --run-dir DIR)"
            ) from err
        self.cfg = cfg = config_from_dict(self.ckpt["config"])
        if cfg.obs != "state":
            raise DemoError(
                f"--expert {run_dir} is a {cfg.obs} run; an expert must be an oracle-state run "
                f"(mvp train --task {task} --obs state)"
            )
        theirs = (cfg.task, cfg.task_version, tuple(cfg.task_options))
        if theirs != (task, version, tuple(options)):
            raise DemoError(
                f"--expert {run_dir} was trained on {cfg.task}-v{cfg.task_version} "
                f"{list(cfg.task_options)}, not {task}-v{version} {list(options)}: demonstrate "
                "with a run of the same task, version and options"
            )
        self.name = f"ppo:{os.path.abspath(run_dir)}@{self.ckpt['iteration']}"
        """What the demo shards record as their demonstrator: the run and its iteration."""

    def actor(self, env: Any) -> Any:
        """(obs -> (N, A) actions) on `env`, whose observations hold the oracle state."""
        import torch  # only when the demonstrator is a PPO checkpoint

        model, _ = build_model(self.cfg, env)
        model.load_state_dict(self.ckpt["model"])
        model.eval()

        def act(obs: dict[str, Any]) -> np.ndarray:
            with torch.no_grad():
                return model.act(model_obs(obs, None), deterministic=True)[0].numpy()

        return act


def _collect_batch(env: Any, act: Any, seed: int) -> list[Episode]:
    """Every env's first episode, from a reset with `seed`; `act(obs)` gives the actions."""
    n = env.num_envs
    obs = env.reset(seed=seed)
    keys = {"pixels": IMAGE_KEY, "proprio": "proprio", "state": "state"}
    logs: list[dict[str, list]] = [
        {"actions": [], "rewards": [], **{k: [] for k in obs}} for _ in range(n)
    ]
    results: list[Episode | None] = [None] * n
    while any(r is None for r in results):
        actions = np.clip(act(obs), -1.0, 1.0).astype(np.float32)
        current = {k: v.cpu().numpy() for k, v in obs.items()}
        obs, reward, terminated, _, info = env.step(actions)
        done = info["done"].cpu().numpy()
        reward = reward.cpu().numpy()
        for i in range(n):
            if results[i] is not None:
                continue
            log = logs[i]
            log["actions"].append(actions[i])
            log["rewards"].append(reward[i])
            for k in current:
                log[k].append(current[k][i])
            if done[i]:
                results[i] = Episode(
                    actions=np.stack(log["actions"]),
                    rewards=np.asarray(log["rewards"], dtype=np.float32),
                    obs={keys[k]: _stack(k, log[k]) for k in current},
                    success=bool(info["success"][i]),
                    terminated=bool(terminated[i]),
                    seed=seed,
                )
                logs[i] = {}
    return [r for r in results if r is not None]


def _stack(key: str, frames: list[np.ndarray]) -> np.ndarray:
    x = np.stack(frames)
    if key == "pixels":  # (T, 3, H, W) as the env gives them -> robomimic's (T, H, W, 3)
        return np.ascontiguousarray(x.transpose(0, 2, 3, 1).astype(np.uint8))
    return x.astype(np.float32)
