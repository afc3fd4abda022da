"""The study file: the paper's protocol (tasks x encoders x learning rates x seeds, PPO or
behaviour cloning) as one typed, validated TOML file, expanded into ordinary runs.

    name = "oracle-v1"
    method = "ppo"                       # "ppo" or "bc"
    tasks = ["FrankaReach", "KukaReach"]
    task_version = 1                     # default: the benchmark's
    task_options = []                    # KEY=VALUE, for every task
    obs = "state"                        # "state" or "pixels"
    seeds = [0, 1]
    learning_rates = [5e-4, 1e-3, 1.5e-3]   # [] or absent: the task preset
    iterations = 0                       # PPO iterations (0: the preset); BC: see [bc]
    image_size = 64                      # pixels
    eval_episodes = 200
    args = ["--num-envs", "256"]         # more `mvp train` / `mvp bc train` flags, every run

    [encoders]                           # label = encoder, for obs = "pixels"
    mae = "vit_patch8.mae_pixmc_cpu_tiny"
    random = { encoder = "vit_patch8.mae_pixmc_cpu_tiny", random = true }
    maebf16 = { encoder = "vit_patch8.mae_pixmc_cpu_tiny", dtype = "bf16" }   # feature precision
    state = "state"                      # the oracle state beside them (its runs: --obs state)

    [bc]                                 # method = "bc"
    demos = [25, 100]                    # demonstrations per run (a grid axis)
    collect = 105                        # episodes collected per task (the last 5 validate)
    steps = 3000
    [bc.experts]                         # task = an oracle-state PPO run folder (relative to
    FrankaPick = "runs/FrankaPick-v1-state-s0"   # where the study runs) that demonstrates
                                         # instead of the scripted solver (`--expert`)

    [[override]]                         # runs matching every given key get more flags
    task = "FrankaMove"
    args = ["--ppo.no-clip-value-loss"]

    [records]                            # a run's record under another name (`--records`):
    "FrankaReach-v1-state-lrpreset-s0" = "FrankaReach-v1-state-s0"   # made before the study

    [executor]
    kind = "local"                       # "local" or "slurm"
    parallel = 1                         # local: runs at once
    [executor.slurm]                     # slurm (through submitit)
    partition = "gpu"
    gpus = 1
    cpus = 10
    time_min = 720
    account = ""
    array_parallelism = 64

Every key is checked (an unknown one is an error that lists the known ones), and so are the task
and encoder names, before anything runs. The executor is not part of the study's definition: the
same study may run locally, then on a cluster.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from mvp.encoders.loading import TIMM_PREFIX
from mvp.encoders.weights import find_weights
from mvp.envs.core import IMAGE_SIZE
from mvp.envs.tasks import TASKS, VERSION, VERSIONS, parse_task_options
from mvp.errors import UserError


class StudyError(UserError, ValueError):
    """A study file or study folder that cannot be used as it is."""


STATE = "state"
"""The `encoder` that stands for the oracle state: a pixel study's ceiling beside its encoders."""


@dataclass(frozen=True)
class Encoder:
    label: str
    encoder: str
    random: bool = False
    path: str = ""
    dtype: str = "auto"
    """The features' precision (`mvp train --encoder-dtype`): auto, fp32 or bf16."""
    image_size: int = 0
    """This entry's frame side (0: the study's `image_size`): an encoder made for other frames."""
    iterations: int = 0
    """This entry's PPO iterations (0: the study's `iterations`)."""
    learning_rate: float = 0.0
    """This entry's one learning rate (0: the study's `learning_rates`)."""
    args: tuple[str, ...] = ()
    """More `mvp train` flags for this entry's runs (after the study's `args`): an entry is
    then a recipe (an encoder and how it is trained), e.g. `["--ppo.normalize-value"]`."""

    @property
    def is_state(self) -> bool:
        return self.encoder == STATE


@dataclass(frozen=True)
class Override:
    match: dict[str, Any]
    args: tuple[str, ...]


@dataclass(frozen=True)
class Slurm:
    partition: str = ""
    gpus: int = 1
    cpus: int = 10
    time_min: int = 720
    account: str = ""
    array_parallelism: int = 64
    mem_gb: int = 0


@dataclass(frozen=True)
class Executor:
    kind: str = "local"
    parallel: int = 1
    slurm: Slurm = field(default_factory=Slurm)


@dataclass(frozen=True)
class BCSettings:
    demos: tuple[int, ...] = (25, 100)
    collect: int = 105
    steps: int = 3000
    val_episodes: int = 5
    experts: tuple[tuple[str, str], ...] = ()
    """(task, run folder): the tasks whose demos an oracle-state PPO run gives."""

    def expert(self, task: str) -> str | None:
        return dict(self.experts).get(task)


@dataclass(frozen=True)
class Study:
    name: str
    tasks: tuple[str, ...]
    method: str = "ppo"
    task_version: int = -1
    task_options: tuple[str, ...] = ()
    obs: str = "state"
    seeds: tuple[int, ...] = (0,)
    learning_rates: tuple[float, ...] = ()
    iterations: int = 0
    image_size: int = IMAGE_SIZE
    eval_episodes: int = 200
    args: tuple[str, ...] = ()
    encoders: tuple[Encoder, ...] = ()
    bc: BCSettings = field(default_factory=BCSettings)
    overrides: tuple[Override, ...] = ()
    executor: Executor = field(default_factory=Executor)
    records: tuple[tuple[str, str], ...] = ()
    """(run name, record name) pairs: the runs whose records in a `--records` folder have
    other names than the runs' own (records made before the study, by hand), checked as any
    record is (its config must be the run's)."""

    def definition(self) -> dict[str, Any]:
        """What the study's runs are (everything but the executor), as plain data."""
        d = dataclasses.asdict(self)
        del d["executor"]
        del d["records"]  # where runs' records are found, not what the runs are
        defaults = {f.name: f.default for f in dataclasses.fields(Encoder) if f.name != "label"}
        for enc in d["encoders"]:  # (studies from before these keys keep their definition)
            for key in ("dtype", "image_size", "iterations", "learning_rate", "args"):
                if enc[key] == defaults[key] or (key == "args" and not enc[key]):
                    del enc[key]
        return d

    def definition_hash(self) -> str:
        text = json.dumps(self.definition(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def runs(self) -> list[Run]:
        """Every run of the grid, seed-major (a stopped study still holds complete seeds)."""

        version = VERSION if self.task_version == -1 else self.task_version
        encoders: Sequence[Encoder | None] = self.encoders if self.obs == "pixels" else (None,)
        counts: Sequence[int | None] = self.bc.demos if self.method == "bc" else (None,)
        rates: Sequence[float | None] = self.learning_rates or (None,)
        out = []
        for seed in self.seeds:
            for task in self.tasks:
                for enc in encoders:
                    own = (enc.learning_rate,) if enc and enc.learning_rate else rates
                    for count in counts:
                        for lr in own:
                            out.append(Run(self, task, version, enc, count, lr, seed))
        return out


@dataclass(frozen=True)
class Run:
    """One run of a study: an ordinary run folder made by `mvp train` or `mvp bc train`."""

    study: Study
    task: str
    version: int
    encoder: Encoder | None
    demos: int | None
    learning_rate: float | None
    seed: int

    @property
    def encoder_label(self) -> str:
        return self.encoder.label if self.encoder else STATE

    @property
    def obs(self) -> str:
        """This run's observation: the study's, or `state` for its oracle-state entry."""
        return STATE if self.encoder is not None and self.encoder.is_state else self.study.obs

    @property
    def name(self) -> str:
        parts = [f"{self.task}-v{self.version}", self.obs]
        if self.encoder and not self.encoder.is_state:
            parts.append(self.encoder.label)
        if self.demos is not None:
            parts.append(f"d{self.demos}")
        parts.append(f"lr{self.learning_rate:g}" if self.learning_rate else "lrpreset")
        parts.append(f"s{self.seed}")
        return "-".join(parts)

    @property
    def record_name(self) -> str:
        """The name of this run's record in a records folder: its own, or the study's
        `[records]` entry for it."""
        return dict(self.study.records).get(self.name, self.name)

    @property
    def key(self) -> dict[str, Any]:
        """What an override can match on."""
        return {
            "task": self.task,
            "encoder": self.encoder_label,
            "learning_rate": self.learning_rate,
            "seed": self.seed,
            "demos": self.demos,
        }

    def extra_args(self) -> list[str]:
        args = list(self.study.args)
        if self.encoder is not None:
            args += list(self.encoder.args)
        for o in self.study.overrides:
            if all(self.key.get(k) == v for k, v in o.match.items()):
                args += list(o.args)
        return args

    def train_argv(self, run_dir: str, demos_dir: str | None = None) -> list[str]:
        """The `mvp ...` arguments that start this run in `run_dir`."""
        s = self.study
        common = ["--seed", str(self.seed), "--run-dir", run_dir, "--no-progress"]
        if self.learning_rate:
            common += ["--learning-rate", f"{self.learning_rate:g}"]
        enc: list[str] = []
        if self.encoder and not self.encoder.is_state:
            enc = ["--encoder", self.encoder.encoder]
            if self.encoder.path:
                enc += ["--encoder-path", self.encoder.path]
            if self.encoder.random:
                enc += ["--encoder-random"]
            if self.encoder.dtype != "auto":
                enc += ["--encoder-dtype", self.encoder.dtype]
        if s.method == "bc":
            assert demos_dir is not None and self.demos is not None
            argv = [
                "bc",
                "train",
                "--demos",
                demos_dir,
                "--obs",
                self.obs,
                "--episodes",
                str(self.demos),
                "--steps",
                str(s.bc.steps),
                "--val-episodes",
                str(s.bc.val_episodes),
                *enc,
                *common,
            ]
        else:
            argv = [
                "train",
                "--task",
                self.task,
                "--task-version",
                str(self.version),
                "--obs",
                self.obs,
                *enc,
                *common,
            ]
            if s.task_options:
                argv += ["--task-options", *s.task_options]
            iterations = (self.encoder.iterations if self.encoder else 0) or s.iterations
            if iterations:
                argv += ["--iterations", str(iterations)]
            if self.obs == "pixels":
                argv += ["--image-size", str(self.image_size)]
        return argv + self.extra_args()

    @property
    def image_size(self) -> int:
        """The frame side of this run: its encoder entry's, else the study's."""
        return (self.encoder.image_size if self.encoder else 0) or self.study.image_size

    def resume_argv(self, run_dir: str) -> list[str]:
        return ["train", "--resume", run_dir, "--no-progress"]

    def eval_argv(self, run_dir: str) -> list[str]:
        cmd = ["bc", "eval"] if self.study.method == "bc" else ["eval"]
        return [
            *cmd,
            "--run",
            run_dir,
            "--episodes",
            str(self.study.eval_episodes),
            "--video-episodes",
            "0",
        ]

    def demos_argv(self, demos_dir: str) -> list[str]:
        s = self.study
        argv = [
            "demos",
            "collect",
            "--task",
            self.task,
            "--episodes",
            str(s.bc.collect),
            "--out",
            demos_dir,
            "--task-version",
            str(self.version),
            "--image-size",
            str(s.image_size),
            "--no-progress",
        ]
        if s.task_options:
            argv += ["--task-options", *s.task_options]
        expert = s.bc.expert(self.task)
        if expert:
            argv += ["--expert", expert]
        return argv


# -- reading and checking ----------------------------------------------------------------------
_TOP = {
    "name",
    "method",
    "tasks",
    "task_version",
    "task_options",
    "obs",
    "seeds",
    "learning_rates",
    "iterations",
    "image_size",
    "eval_episodes",
    "args",
    "encoders",
    "bc",
    "override",
    "executor",
    "records",
}
_BC = {"demos", "collect", "steps", "val_episodes", "experts"}
_EXECUTOR = {"kind", "parallel", "slurm"}
_SLURM = {f.name for f in dataclasses.fields(Slurm)}
_OVERRIDE_MATCH = {"task", "encoder", "learning_rate", "seed", "demos"}


def _check_keys(table: dict, known: set[str], where: str) -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        raise StudyError(
            f"{where}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; "
            f"known keys: {', '.join(sorted(known))}"
        )


def _typed(value: Any, kind: type | tuple[type, ...], name: str) -> Any:
    if isinstance(value, bool) and kind in (int, float, (int, float)):
        raise StudyError(f"{name} must be a number, not {value!r}")
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise StudyError(f"{name} must be {names}, not {value!r}")
    return value


def _list(value: Any, kind: type | tuple[type, ...], name: str) -> tuple:
    if not isinstance(value, list):
        raise StudyError(f"{name} must be a list, not {value!r}")
    return tuple(_typed(v, kind, f"{name}[{i}]") for i, v in enumerate(value))


def load_study(path: str) -> Study:
    """Read and check a study file (see the module docstring)."""
    try:
        import tomllib  # Python 3.11+; the fallback below
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    if not os.path.isfile(path):
        raise StudyError(f"no study file at {path}; see docs/study.md for the format")
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as err:
        raise StudyError(f"{path} is not valid TOML: {err}") from err
    return parse_study(data, path)


def parse_study(data: dict[str, Any], where: str = "study") -> Study:

    _check_keys(data, _TOP, where)
    for key in ("name", "tasks"):
        if key not in data:
            raise StudyError(f"{where}: `{key}` is required")
    name = _typed(data["name"], str, "name")
    if not re.fullmatch(r"[A-Za-z0-9._-]+", name):
        raise StudyError(f"name {name!r}: use letters, digits, '.', '_' and '-' only")
    method = _typed(data.get("method", "ppo"), str, "method")
    if method not in ("ppo", "bc"):
        raise StudyError(f"method {method!r}: one of ppo, bc")
    tasks = _list(data["tasks"], str, "tasks")
    unknown = [t for t in tasks if t not in TASKS]
    if unknown or not tasks:
        raise StudyError(
            f"tasks: unknown task {', '.join(unknown) or '(none given)'}; registered tasks: "
            f"{', '.join(TASKS)}"
        )
    version = _typed(data.get("task_version", -1), int, "task_version")
    if version != -1 and version not in VERSIONS:
        raise StudyError(f"task_version {version}: one of {', '.join(map(str, VERSIONS))}")
    obs = _typed(data.get("obs", "state"), str, "obs")
    if obs not in ("state", "pixels"):
        raise StudyError(f"obs {obs!r}: one of state, pixels")
    seeds = _list(data.get("seeds", [0]), int, "seeds")
    if not seeds or len(set(seeds)) != len(seeds):
        raise StudyError(f"seeds {list(seeds)}: give at least one, each once")
    rates = _list(data.get("learning_rates", []), (int, float), "learning_rates")
    if any(r <= 0 for r in rates):
        raise StudyError(f"learning_rates {list(rates)}: each must be positive")
    ints = {}
    for key, default, low in (
        ("iterations", 0, 0),
        ("image_size", IMAGE_SIZE, 8),
        ("eval_episodes", 200, 1),
    ):
        ints[key] = _typed(data.get(key, default), int, key)
        if ints[key] < low:
            raise StudyError(f"{key} {ints[key]}: at least {low}")
    encoders = _encoders(data.get("encoders", {}), obs)
    bc = _bc(data.get("bc", {}), method, tasks)
    overrides = tuple(_override(o, i) for i, o in enumerate(data.get("override", [])))
    study = Study(
        name=name,
        tasks=tasks,
        method=method,
        task_version=version,
        task_options=_list(data.get("task_options", []), str, "task_options"),
        obs=obs,
        seeds=seeds,
        learning_rates=tuple(float(r) for r in rates),
        iterations=ints["iterations"],
        image_size=ints["image_size"],
        eval_episodes=ints["eval_episodes"],
        args=_list(data.get("args", []), str, "args"),
        encoders=encoders,
        bc=bc,
        overrides=overrides,
        executor=_executor(data.get("executor", {})),
        records=tuple(
            (k, _typed(v, str, f"records.{k}"))
            for k, v in _typed(data.get("records", {}), dict, "records").items()
        ),
    )
    for task in tasks:  # the options of each task, checked now, not in the first run
        try:
            parse_task_options(task, study.task_options)
        except ValueError as err:
            raise StudyError(f"task_options for {task}: {err}") from err
    _check_runs(study)
    return study


RESERVED_FLAGS = {
    "--task": "tasks",
    "--task-version": "task_version",
    "--task-options": "task_options",
    "--obs": "obs",
    "--seed": "seeds",
    "--learning-rate": "learning_rates (or an encoder entry's learning_rate)",
    "--encoder": "[encoders]",
    "--encoder-path": "[encoders] path",
    "--encoder-random": "[encoders] random",
    "--encoder-dtype": "[encoders] dtype",
    "--iterations": "iterations (or an encoder entry's iterations)",
    "--image-size": "image_size (or an encoder entry's image_size)",
    "--run-dir": "the study folder (mvp study run --out)",
    "--resume": "the study folder (a rerun resumes its runs)",
    "--init-from": "a study of its own",
    "--demos": "[bc]",
    "--episodes": "[bc] demos",
}
"""Flags a study sets per run, refused in `args` (they would make a run other than its name
says): flag -> the study key to use instead."""


def _check_runs(study: Study) -> None:
    """Refused before anything runs: `args` that set what the study sets per run, two runs of
    one name (a task listed twice, learning rates that print alike), and an override that
    matches no run."""
    places = [("args", study.args)]
    places += [(f"encoders.{e.label}.args", e.args) for e in study.encoders]
    places += [(f"override[{i}].args", o.args) for i, o in enumerate(study.overrides)]
    for where, args in places:
        for arg in args:
            flag = arg.split("=", 1)[0]
            if flag in RESERVED_FLAGS:
                raise StudyError(
                    f"{where}: {flag} is set per run by the study; use {RESERVED_FLAGS[flag]} "
                    "instead"
                )
    if len(set(study.tasks)) != len(study.tasks):
        twice = sorted({t for t in study.tasks if study.tasks.count(t) > 1})
        raise StudyError(f"tasks: {', '.join(twice)} listed twice; give each task once")
    runs = study.runs()
    names: dict[str, Run] = {}
    for run in runs:
        other = names.setdefault(run.name, run)
        if other is not run:
            raise StudyError(
                f"two runs would share the folder {run.name} (learning rates "
                f"{other.learning_rate!r} and {run.learning_rate!r}, encoders "
                f"{other.encoder_label} and {run.encoder_label}); make them differ as printed"
            )
    unknown = [k for k, _ in study.records if k not in names]
    if unknown:
        raise StudyError(
            f"records: {', '.join(unknown)} is no run of the study; its runs: " + ", ".join(names)
        )
    if study.records and study.method != "ppo":
        raise StudyError("records: run records are a PPO study's (a BC study's runs have none)")
    taken: dict[str, str] = {}
    for key, value in study.records:
        other = taken.setdefault(value, key)
        if other != key or (value in names and value != key):
            raise StudyError(
                f"records: {key} = {value!r}, but {value!r} is already the record of "
                f"{other if other != key else value}: give each run a record of its own"
            )
    for i, o in enumerate(study.overrides):
        if not any(all(r.key.get(k) == v for k, v in o.match.items()) for r in runs):
            values = {k: sorted({str(r.key[k]) for r in runs}) for k in o.match}
            raise StudyError(
                f"override[{i}] ({', '.join(f'{k} = {v!r}' for k, v in o.match.items())}) "
                "matches no run; the runs have "
                + "; ".join(f"{k}: {', '.join(v)}" for k, v in values.items())
            )


def _encoders(table: Any, obs: str) -> tuple[Encoder, ...]:

    _typed(table, dict, "encoders")
    if obs == "pixels" and not table:
        raise StudyError('obs = "pixels" needs an [encoders] table (label = encoder name)')
    if obs == "state" and table:
        raise StudyError('[encoders] is for obs = "pixels"; obs = "state" uses none')
    out = []
    for label, value in table.items():
        if not re.fullmatch(r"[A-Za-z0-9_]+", label):
            raise StudyError(f"encoders: label {label!r}: letters, digits and '_' only")
        if isinstance(value, str):
            value = {"encoder": value}
        _typed(value, dict, f"encoders.{label}")
        keys = {"encoder", "random", "path", "dtype", "image_size", "iterations"}
        _check_keys(value, keys | {"learning_rate", "args"}, f"encoders.{label}")
        where = f"encoders.{label}"
        enc = Encoder(
            label,
            _typed(value.get("encoder", ""), str, f"{where}.encoder"),
            _typed(value.get("random", False), bool, f"{where}.random"),
            _typed(value.get("path", ""), str, f"{where}.path"),
            _typed(value.get("dtype", "auto"), str, f"{where}.dtype"),
            _typed(value.get("image_size", 0), int, f"{where}.image_size"),
            _typed(value.get("iterations", 0), int, f"{where}.iterations"),
            float(_typed(value.get("learning_rate", 0.0), (int, float), f"{where}.learning_rate")),
            _list(value.get("args", []), str, f"{where}.args"),
        )
        for key in ("image_size", "iterations", "learning_rate"):
            if getattr(enc, key) < 0:
                raise StudyError(f"{where}.{key} must be positive (0: the study's), not "
                                 f"{getattr(enc, key)!r}")  # fmt: skip
        if enc.dtype not in ("auto", "fp32", "bf16"):
            raise StudyError(
                f"encoders.{label}.dtype: {enc.dtype!r} is not a feature precision; give "
                '"auto", "fp32" or "bf16"'
            )
        if enc.is_state:
            out.append(enc)
            continue
        named = find_weights(enc.encoder) is not None or enc.encoder.startswith(TIMM_PREFIX)
        if not named and not os.path.isfile(enc.encoder):
            raise StudyError(
                f"encoders.{label}: {enc.encoder!r} is neither a registered encoder (see `mvp "
                f"encoders list`), nor `{TIMM_PREFIX}MODEL`, nor a file here, nor {STATE!r} "
                "(the oracle state)"
            )
        if os.path.isfile(enc.encoder):
            enc = dataclasses.replace(enc, encoder=os.path.abspath(enc.encoder))
        out.append(enc)
    return tuple(out)


def _bc(table: Any, method: str, tasks: Sequence[str] = ()) -> BCSettings:
    _typed(table, dict, "bc")
    _check_keys(table, _BC, "[bc]")
    if method != "bc":
        if table:
            raise StudyError('[bc] is for method = "bc"')
        return BCSettings()
    demos = _list(table.get("demos", [25, 100]), int, "bc.demos")
    s = BCSettings(
        demos=demos,
        collect=_typed(table.get("collect", 105), int, "bc.collect"),
        steps=_typed(table.get("steps", 3000), int, "bc.steps"),
        val_episodes=_typed(table.get("val_episodes", 5), int, "bc.val_episodes"),
        experts=_experts(table.get("experts", {}), tasks),
    )
    if not demos or min(demos) < 1 or s.steps < 1 or s.val_episodes < 0:
        raise StudyError(f"[bc]: demos, steps must be positive, val_episodes >= 0 ({s})")
    if s.collect < max(demos) + s.val_episodes:
        raise StudyError(
            f"bc.collect {s.collect}: at least the largest demo count plus the held-out "
            f"episodes ({max(demos)} + {s.val_episodes}); more where the solver sometimes fails"
        )
    return s


def _experts(table: Any, tasks: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """[bc.experts]: task = run folder, checked to exist (a missing one would fail only when
    its task's demos are collected), made absolute."""
    _typed(table, dict, "bc.experts")
    out = []
    for task, path in table.items():
        if task not in tasks:
            raise StudyError(f"bc.experts.{task}: not one of the study's tasks {list(tasks)}")
        _typed(path, str, f"bc.experts.{task}")
        if not os.path.isfile(os.path.join(path, "checkpoint.pt")):
            raise StudyError(
                f"bc.experts.{task}: {path!r} is not a run folder with a checkpoint.pt (from "
                f"here, {os.getcwd()}); train one with `mvp train --task {task} --obs state`"
            )
        out.append((task, os.path.abspath(path)))
    return tuple(out)


def _override(table: Any, i: int) -> Override:
    where = f"override[{i}]"
    _typed(table, dict, where)
    _check_keys(table, _OVERRIDE_MATCH | {"args"}, where)
    match = {k: v for k, v in table.items() if k != "args"}
    if "learning_rate" in match:
        match["learning_rate"] = float(match["learning_rate"])
    return Override(match, _list(table.get("args", []), str, f"{where}.args"))


def _executor(table: Any) -> Executor:
    _typed(table, dict, "executor")
    _check_keys(table, _EXECUTOR, "[executor]")
    kind = _typed(table.get("kind", "local"), str, "executor.kind")
    if kind not in ("local", "slurm"):
        raise StudyError(f"executor.kind {kind!r}: one of local, slurm")
    parallel = _typed(table.get("parallel", 1), int, "executor.parallel")
    if parallel < 1:
        raise StudyError("executor.parallel: at least 1")
    slurm_table = _typed(table.get("slurm", {}), dict, "executor.slurm")
    _check_keys(slurm_table, _SLURM, "[executor.slurm]")
    slurm = Slurm(**slurm_table)
    return Executor(kind, parallel, slurm)
