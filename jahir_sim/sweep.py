"""Many episodes: a grid of scenario variants × seeds, run in parallel, stored as Parquet shards.

A sweep file (TOML) names a base scenario and axes over dotted scenario keys:

```toml
scenario = "policy_kalman.toml"    # relative to this file; or an inline [base] table
seeds_per_cell = 50
seed = 1                           # the root of every episode seed
mode = "timing"                    # or "physics"
batch_size = 5000                  # episodes per task (default 5000 timing, 1 physics)
paired = ["policy"]                # axes that share seeds (common random numbers); the default

[axes]
"human.noise_sd" = [0.5, 1, 2, 4]                 # grid values
policy = ["kalman", "pooled", "reactive", "oracle"]
"disturbance.rate" = {low = 0.0, high = 0.1, n = 3}   # n values drawn uniformly, stored
"task.towers" = {choices = [1, 2, 3, 4, 5, 6], n = 2}  # n of the choices, drawn without replacement
```

The cells are the Cartesian product of the axes in file order (the first axis varies slowest);
`cell` is the index in that product. Each cell runs `seeds_per_cell` episodes with seed indices
0 … seeds_per_cell−1; the *episode key* is (cell, seed_index).

Seeds (common random numbers). Let G be the cell's values of the axes *not* in `paired`, as the
canonical JSON object `json.dumps({key: value, ...}, sort_keys=True, separators=(",", ":"))`, and
w0…w3 the first 16 bytes of its SHA-256 read as four big-endian uint32. The cell's seed set is
`SeedSequence(entropy=seed, spawn_key=(w0, w1, w2, w3))`, episode i is its i-th spawned child
(`.spawn(seeds_per_cell)[i]`, i.e. `SeedSequence(seed, spawn_key=(w0, w1, w2, w3, i))`), and the
integer handed to the episode function (and stored in the `seed` column) is
`int(child.generate_state(1, numpy.uint64)[0] >> 1)` (63 bits, fits Parquet int64). So cells that
differ only in paired axes (the policy) get identical seeds, and any other difference — or
another seed index — gives an independent stream. Random axis values are drawn from
`default_rng(SeedSequence(seed, spawn_key=(0x5eed, w0, w1, w2, w3)))` with w from the SHA-256 of
the axis key, and stored in `sweep.json`.

The episode function (`EpisodeFn`) is resolved by name, `"module:function"`, at call time (also
inside worker processes), default `jahir_sim.episodes:run_batch`. It receives the base scenario
with the cell's axis values applied, the seeds of a batch, and the mode, and returns the summaries
(`jahir_sim.result.SUMMARY_FIELDS`) of its seeds in either form:
- rows: a list with one dict per seed, each value a number or None (missing);
- columns: a dict of one numeric 1-D array (or list of numbers) per field, one value per seed,
  NaN or ±inf where a value is missing (what `run_batch` returns: no Python object per episode).
Either way non-finite numbers are stored as null, and the integer fields (`INT_SUMMARY_FIELDS`)
must hold whole numbers. Each episode's summary must depend only on (scenario, its seed, mode) —
not on the other seeds of the batch — except `wall_time` and `real_time_factor`. If a batch call
raises or breaks this contract, its episodes are retried one by one; an episode that still does
becomes a row with the message in `error`.

A task's rows (`run_task`) are a pyarrow Table built column-wise in the worker, which also encodes
it as the task's Parquet shard (`run_task_encoded`); the sweep process only writes the bytes.

Output directory: `sweep.json` (the resolved sweep and its hash), `shards/*.parquet` (one per task,
written to a temp name and renamed atomically), and after the run `summary.csv`, `summary.md`
and `plots/` (see `jahir_sim.sweep_report`). `read_results(DIR)` gives one row per episode,
deduplicated and sorted by episode key, whatever the workers, backend or interruptions.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import itertools
import json
import math
import os
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TextIO

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, ValidationError

from jahir_sim.config import NotATableError, StrictModel, deep_copy, format_validation_error, load_toml, set_dotted
from jahir_sim.errors import InputError, problems_message, short_repr
from jahir_sim.fileio import atomic_open, check_output_dir, read_json
from jahir_sim.result import SUMMARY_FIELDS
from jahir_sim.seeds import child_seed, child_seeds

__all__ = [
    "DASK_CONFIG",
    "DEFAULT_EPISODE_FN",
    "INT_SUMMARY_FIELDS",
    "KEY_COLUMNS",
    "EncodedShard",
    "EpisodeFn",
    "Progress",
    "SweepInterrupted",
    "SweepPlan",
    "Task",
    "check_cells",
    "encode_shard",
    "episode_seed",
    "episode_seeds",
    "load_sweep",
    "plan_from_data",
    "read_manifest",
    "read_results",
    "resolve_episode_fn",
    "run_sweep",
    "run_task",
    "run_task_encoded",
    "write_shard",
    "write_shard_bytes",
]

SummaryRows = list[dict[str, Any]]
SummaryColumns = dict[str, Any]  # field -> numeric array-like with one value per seed
EpisodeFn = Callable[[dict[str, Any], Sequence[int], str], SummaryRows | SummaryColumns]
"""(scenario_data, seeds, mode) -> the seeds' summaries as rows or columns; may raise for a bad episode."""

DEFAULT_EPISODE_FN = "jahir_sim.episodes:run_batch"
MANIFEST = "sweep.json"
SHARDS = "shards"
FORMAT_VERSION = 1
KEY_COLUMNS: tuple[str, ...] = ("cell", "seed_index", "seed", "mode")
INT_SUMMARY_FIELDS: frozenset[str] = frozenset(
    {"barrier_deliveries", "robot_hand_contacts", "mujoco_warnings", "physics_steps", "barrier_blocked_by_robot_steps",
     "robot_scenery_contact_steps"}
)
RESERVED = frozenset({*KEY_COLUMNS, *SUMMARY_FIELDS, "error"})
DEFAULT_BATCH = {"timing": 5000, "physics": 1}
SCHEDULER_TIMEOUT = 30.0  # seconds to wait for a --scheduler to answer
#: Largest sweep accepted: episodes (the run keeps one bool per episode in memory) and cells (each
#: cell's scenario is validated before anything runs). Refused before anything is created.
MAX_EPISODES = 10**9
MAX_CELLS = 100_000
LOCK = ".sweep.lock"

Scalar = bool | int | float | str
AxisType = Literal["bool", "int", "float", "str"]


# --------------------------------------------------------------------------------------------
# The sweep file
# --------------------------------------------------------------------------------------------


class RandomRange(StrictModel):
    """`{low, high, n}`: n values drawn uniformly from [low, high), sorted."""

    low: float
    high: float
    n: int = Field(gt=0)


class RandomChoice(StrictModel):
    """`{choices, n}`: n of the choices drawn without replacement, kept in the choices' order."""

    choices: list[Scalar] = Field(min_length=1)
    n: int = Field(gt=0)


class SweepFile(StrictModel):
    """The top level of a sweep TOML (axes are checked separately, to name them properly)."""

    scenario: str | None = None
    base: dict[str, Any] | None = None
    axes: dict[str, Any] = Field(default_factory=dict)
    seeds_per_cell: int = Field(gt=0)
    seed: int = Field(0, ge=0)
    mode: Literal["timing", "physics"] = "timing"
    batch_size: int | None = Field(None, gt=0)
    paired: list[str] = Field(default_factory=lambda: ["policy"])
    description: str = ""


@dataclass(frozen=True)
class Axis:
    key: str
    values: tuple[Any, ...]
    kind: AxisType
    drawn: bool = False  # values drawn from a random range / choices

    @property
    def numeric(self) -> bool:
        return self.kind in ("int", "float")


@dataclass(frozen=True)
class SweepPlan:
    """A validated sweep: the base scenario, the axes with their values, seeds and mode."""

    base: dict[str, Any]
    axes: tuple[Axis, ...]
    seeds_per_cell: int
    seed: int
    mode: str
    batch_size: int
    paired: tuple[str, ...]
    source: str = "<sweep>"
    description: str = ""

    @property
    def n_cells(self) -> int:
        return math.prod(len(a.values) for a in self.axes)

    @property
    def n_episodes(self) -> int:
        return self.n_cells * self.seeds_per_cell

    @property
    def axis_keys(self) -> tuple[str, ...]:
        return tuple(a.key for a in self.axes)

    def cell_values(self, cell: int) -> dict[str, Any]:
        """The axis values of cell `cell` (row-major over the axes, first axis slowest)."""
        if not 0 <= cell < self.n_cells:
            raise IndexError(f"cell {cell} out of range 0..{self.n_cells - 1}")
        out: dict[str, Any] = {}
        rest = cell
        for axis in reversed(self.axes):
            rest, i = divmod(rest, len(axis.values))
            out[axis.key] = axis.values[i]
        return {a.key: out[a.key] for a in self.axes}

    def cells(self) -> Iterator[tuple[int, dict[str, Any]]]:
        for cell, combo in enumerate(itertools.product(*(a.values for a in self.axes))):
            yield cell, dict(zip(self.axis_keys, combo, strict=True))

    def scenario(self, cell: int) -> dict[str, Any]:
        """The base scenario with the cell's axis values set at their dotted keys (a copy)."""
        data = deep_copy(self.base)
        for key, value in self.cell_values(cell).items():
            _set_dotted(data, key, value)
        return data

    def seed_group(self, cell: int) -> tuple[int, ...]:
        """The spawn key of the cell's seed set: a hash of its non-paired axis values."""
        values = {k: v for k, v in self.cell_values(cell).items() if k not in self.paired}
        return _hash_words(_canonical(values))

    def definition(self) -> dict[str, Any]:
        """Everything that determines the results (hashed into the manifest)."""
        return {
            "format": FORMAT_VERSION,
            "base": self.base,
            "axes": [{"key": a.key, "values": list(a.values), "kind": a.kind, "drawn": a.drawn} for a in self.axes],
            "seeds_per_cell": self.seeds_per_cell,
            "seed": self.seed,
            "mode": self.mode,
            "paired": list(self.paired),
        }

    def digest(self) -> str:
        return hashlib.sha256(_canonical(self.definition()).encode()).hexdigest()


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def _hash_words(text: str) -> tuple[int, ...]:
    digest = hashlib.sha256(text.encode()).digest()
    return tuple(int.from_bytes(digest[i : i + 4], "big") for i in range(0, 16, 4))


def _set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    try:
        set_dotted(data, key, value)
    except NotATableError as err:
        raise InputError(f"{err.path} is a value ({err.value!r}) in the base scenario, not a table") from None


def _qkey(key: str) -> str:
    return f'"{key}"' if "." in key else key


def episode_seed(root: int, group: Sequence[int], index: int) -> int:
    """The seed of episode `index` of the seed set `group` (see the module docstring)."""
    return child_seed(root, group, index)


def episode_seeds(root: int, group: Sequence[int], indices: ArrayLike) -> NDArray[np.int64]:
    """`episode_seed` for many indices at once (`jahir_sim.seeds.child_seeds`: the same numbers)."""
    return child_seeds(root, group, indices)


def _kind(values: Sequence[Any]) -> AxisType | None:
    """One type per axis; ints and floats mix (→ float). None if the types do not go together."""
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if any(isinstance(v, bool) for v in values):
        return None
    if all(isinstance(v, int) for v in values):
        return "int"
    if all(isinstance(v, int | float) for v in values):
        return "float"
    if all(isinstance(v, str) for v in values):
        return "str"
    return None


def _sub_problems(err: ValidationError, model: type[StrictModel], prefix: str = "") -> list[str]:
    """The lines of `format_validation_error`, their dotted paths put under `prefix`."""
    lines = format_validation_error(err, model, "").splitlines()[1:]
    return [f"  {prefix}.{line.strip()}" if prefix else line for line in lines]


def _check_axis(key: str, raw: Any, root: int, problems: list[str]) -> Axis | None:
    where = f"axes.{_qkey(key)}"
    if not key or any(not p.strip() for p in key.split(".")):
        problems.append(f"  {where}: not a dotted scenario key (expected e.g. human.noise_sd)")
        return None
    if key in RESERVED:
        problems.append(f"  {where}: {key!r} is a result column name; sweep a scenario key instead")
        return None
    drawn = False
    if isinstance(raw, list):
        values: list[Any] = list(raw)
        if not values:
            problems.append(f"  {where}: needs at least one value (got [])")
            return None
        if any(isinstance(v, dict | list) for v in values):
            problems.append(f"  {where}: values must be numbers, strings or booleans (got {raw!r})")
            return None
    elif isinstance(raw, dict):
        rng = np.random.default_rng(np.random.SeedSequence(root, spawn_key=(0x5EED, *_hash_words(key))))
        model: type[StrictModel] = RandomChoice if "choices" in raw else RandomRange
        try:
            spec = model.model_validate(raw)
        except ValidationError as err:
            problems.extend(_sub_problems(err, model, where))
            return None
        drawn = True
        if isinstance(spec, RandomRange):
            if not (math.isfinite(spec.low) and math.isfinite(spec.high) and spec.high > spec.low):
                problems.append(f"  {where}: needs finite low < high (got low={spec.low}, high={spec.high})")
                return None
            values = sorted(float(v) for v in rng.uniform(spec.low, spec.high, size=spec.n))
        else:
            assert isinstance(spec, RandomChoice)
            if spec.n > len(spec.choices):
                problems.append(f"  {where}.n: must be ≤ the number of choices, {len(spec.choices)} (got {spec.n})")
                return None
            picked = sorted(int(i) for i in rng.choice(len(spec.choices), size=spec.n, replace=False))
            values = [spec.choices[i] for i in picked]
    else:
        problems.append(
            f"  {where}: expected a list of values, {{low=…, high=…, n=…}} or {{choices=[…], n=…}} (got {raw!r})"
        )
        return None
    kind = _kind(values)
    if kind is None:
        problems.append(f"  {where}: values must all be numbers, all strings or all booleans (got {values!r})")
        return None
    if kind == "float":
        values = [float(v) for v in values]
        if not all(math.isfinite(v) for v in values):
            problems.append(f"  {where}: values must be finite numbers (got {values!r})")
            return None
    if len(set(values)) != len(values):
        problems.append(f"  {where}: values repeat (got {values!r}); each value once")
        return None
    return Axis(key, tuple(values), kind, drawn)


def plan_from_data(data: dict[str, Any], source: str = "<sweep>", base_dir: Path | None = None) -> SweepPlan:
    """Validate a parsed sweep TOML; one InputError lists every problem with its dotted path."""
    problems: list[str] = []
    top: SweepFile | None = None
    try:
        top = SweepFile.model_validate(data)
    except ValidationError as err:
        problems.extend(_sub_problems(err, SweepFile))
    raw_axes = data.get("axes", {})
    root = data.get("seed", 0) if isinstance(data.get("seed", 0), int) else 0
    axes: list[Axis] = []
    if isinstance(raw_axes, dict):
        for key, raw in raw_axes.items():
            axis = _check_axis(str(key), raw, max(int(root), 0), problems)
            if axis is not None:
                axes.append(axis)
    for axis in axes:
        for other in axes:
            if other.key.startswith(axis.key + "."):
                problems.append(f"  axes.{_qkey(other.key)}: inside axis {_qkey(axis.key)}, which sets a value there; "
                                "sweep one or the other")
    base: dict[str, Any] = {}
    if top is not None:
        if (top.scenario is None) == (top.base is None):
            problems.append("  scenario: give exactly one of `scenario = \"file.toml\"` or an inline [base] table")
        elif top.scenario is not None:
            path = Path(top.scenario)
            if not path.is_absolute() and base_dir is not None:
                path = base_dir / path
            try:
                base = load_toml(path)
            except InputError as err:
                problems.append(f"  scenario: {err}")
        else:
            base = dict(top.base or {})
        if "paired" in top.model_fields_set:
            for name in top.paired:
                if name not in raw_axes:
                    problems.append(f"  paired: {name!r} is not an axis (axes: {', '.join(raw_axes) or 'none'})")
        for axis in axes:
            try:
                _set_dotted(deep_copy(base), axis.key, axis.values[0])
            except InputError as err:
                problems.append(f"  axes.{_qkey(axis.key)}: cannot set it: {err}")
    if top is not None and not problems:
        n_cells = math.prod(len(a.values) for a in axes)
        if n_cells > MAX_CELLS:
            problems.append(f"  axes: {n_cells} cells (the product of the axes' lengths); at most {MAX_CELLS} "
                            "are accepted, split the sweep into several files")
        elif n_cells * top.seeds_per_cell > MAX_EPISODES:
            problems.append(
                f"  seeds_per_cell: {n_cells} cells × {top.seeds_per_cell} seeds = "
                f"{n_cells * top.seeds_per_cell:.3g} episodes; at most {MAX_EPISODES:.0e} are accepted "
                f"(got {top.seeds_per_cell})"
            )
    if problems:
        raise InputError(problems_message(source, problems))
    assert top is not None
    return SweepPlan(
        base=base,
        axes=tuple(axes),
        seeds_per_cell=top.seeds_per_cell,
        seed=top.seed,
        mode=top.mode,
        batch_size=top.batch_size or DEFAULT_BATCH[top.mode],
        paired=tuple(top.paired),
        source=source,
        description=top.description,
    )


def check_cells(plan: SweepPlan, max_lines: int = 10) -> None:
    """Validate every cell's scenario (the base with the cell's axis values) as the default episode
    function will (`scenario.scenario_from_dict`: types, ranges, unknown keys, checks between tables),
    before anything runs: a misspelt axis key or a value invalid in one cell is one InputError
    listing the cells and their problems, not a sweep of failed rows.
    """
    from jahir_sim.scenario import scenario_from_dict

    problems: list[str] = []
    bad_cells = 0
    seen: set[str] = set()
    for cell, values in plan.cells():
        try:
            scenario_from_dict(plan.scenario(cell), source="scenario")
        except InputError as err:
            bad_cells += 1
            first, *rest = str(err).splitlines()  # `problems_message`: one line, or a count and the problems
            lines = [ln.strip() for ln in rest] or [first.removeprefix("scenario: ")]
            where = ", ".join(f"{k} = {short_repr(v, 40)}" for k, v in values.items()) or "the base scenario"
            for line in lines:
                if line not in seen:  # the same problem in many cells is listed once, with its first cell
                    seen.add(line)
                    problems.append(f"  cell {cell} ({where}): {line}")
    if problems:
        shown = problems[:max_lines]
        if len(problems) > max_lines:
            shown.append(f"  … and {len(problems) - max_lines} more")
        raise InputError(
            f"{plan.source}: {bad_cells} of {plan.n_cells} cell(s) are not valid scenarios; nothing was run\n"
            + "\n".join(shown)
        )


def load_sweep(path: str | Path) -> SweepPlan:
    """Read and validate a sweep TOML file (a `scenario` path is relative to it)."""
    path = Path(path)
    return plan_from_data(load_toml(path), str(path), path.parent)


# --------------------------------------------------------------------------------------------
# Episode function and tasks (run in worker processes)
# --------------------------------------------------------------------------------------------

_FN_CACHE: dict[str, EpisodeFn] = {}


def resolve_episode_fn(name: str) -> EpisodeFn:
    """Import `module:function`; InputError saying what is missing and what to do."""
    if name in _FN_CACHE:
        return _FN_CACHE[name]
    module_name, sep, attr = name.partition(":")
    if not sep or not module_name or not attr:
        raise InputError(f"episode function {name!r}: expected module:function, e.g. {DEFAULT_EPISODE_FN}")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name and module_name.startswith(err.name):
            raise InputError(
                f"episode function {name}: no module {module_name!r} (is the episode runner installed?); "
                "pass --episode-fn module:function"
            ) from None
        raise InputError(f"episode function {name}: importing {module_name} failed: {err}") from None
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise InputError(f"episode function {name}: module {module_name} has no function {attr!r}")
    _FN_CACHE[name] = fn
    return fn


@dataclass(frozen=True)
class Task:
    """A batch of episodes of one cell: everything a worker needs, picklable."""

    episode_fn: str
    cell: int
    axis_values: dict[str, Any]
    scenario: dict[str, Any]
    root: int
    group: tuple[int, ...]
    seed_indices: tuple[int, ...] | range  # a range when contiguous (cheap to build and to pickle)
    mode: str
    axis_kinds: tuple[AxisType, ...] = ()  # the axes' column types, in axis_values order; () = from the values

    @property
    def axes(self) -> tuple[Axis, ...]:
        """The task's axes (its own values only): what the shard's schema needs."""
        kinds = self.axis_kinds or tuple(_kind([v]) or "str" for v in self.axis_values.values())
        return tuple(Axis(k, (v,), kind) for (k, v), kind in zip(self.axis_values.items(), kinds, strict=True))

    @property
    def name(self) -> str:
        first, last = self.seed_indices[0], self.seed_indices[-1]
        return f"c{self.cell:07d}-s{first:07d}-{last:07d}-n{len(self.seed_indices)}"


def _summary_row(summary: Any) -> dict[str, float]:
    """One episode's summary dict as floats (NaN = missing); ValueError naming a bad field."""
    if not isinstance(summary, dict):
        raise ValueError(f"episode function returned {type(summary).__name__}, expected a dict of summary values")
    missing = [k for k in SUMMARY_FIELDS if k not in summary]
    if missing:
        raise ValueError(f"episode summary lacks {', '.join(missing)}")
    row: dict[str, float] = {}
    for k in SUMMARY_FIELDS:
        v = summary[k]
        if isinstance(v, np.generic):
            v = v.item()
        if v is None:
            row[k] = math.nan
        elif isinstance(v, bool) or not isinstance(v, int | float):
            raise ValueError(f"episode summary {k}: expected a number or None (got {v!r})")
        else:
            row[k] = float(v)
    return row


def _summary_columns(out: Any, n: int) -> dict[str, NDArray[np.float64]]:
    """An EpisodeFn's result for n seeds, rows or columns, as float64 columns (NaN = missing).

    Raises:
        ValueError: the result breaks the EpisodeFn contract, naming the field and what is wrong.
    """
    columns: dict[str, NDArray[np.float64]] = {}
    if isinstance(out, dict):
        missing = [k for k in SUMMARY_FIELDS if k not in out]
        if missing:
            raise ValueError(f"episode summary lacks {', '.join(missing)}")
        for k in SUMMARY_FIELDS:
            arr = np.asarray(out[k])
            if arr.dtype.kind not in "iuf":
                raise ValueError(f"episode summary column {k}: expected numbers (got {arr.dtype} values)")
            if arr.shape != (n,):
                raise ValueError(f"episode summary column {k}: expected {n} values, one per seed "
                                 f"(got shape {arr.shape})")
            columns[k] = arr.astype(np.float64)
    elif isinstance(out, list | tuple):
        if len(out) != n:
            raise ValueError(f"episode function returned {len(out)} summaries for {n} seeds")
        rows = [_summary_row(o) for o in out]
        columns = {k: np.array([r[k] for r in rows], dtype=np.float64).reshape(n) for k in SUMMARY_FIELDS}
    else:
        raise ValueError(f"episode function returned {type(out).__name__}, expected a list of summary dicts "
                         "or a dict of summary columns")
    for k in INT_SUMMARY_FIELDS:
        col = columns[k]
        bad = np.isfinite(col) & ((col != np.round(col)) | (np.abs(col) > 2.0**53))
        if bad.any():
            raise ValueError(f"episode summary {k}: expected a whole number (got {float(col[bad][0])!r})")
    for col in columns.values():
        col[~np.isfinite(col)] = np.nan
    return columns


def _error_text(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"


def run_task(task: Task) -> Any:
    """Run one task: a pyarrow Table with one row per episode (in seed-index order), the shard's
    columns; failed episodes are rows with `error` and null summaries.

    The batch is first run in one call; if that raises (or breaks the EpisodeFn contract), each
    episode is run alone so that only the bad ones fail.
    """
    fn = resolve_episode_fn(task.episode_fn)
    si = task.seed_indices
    indices = (np.arange(si.start, si.stop, si.step, dtype=np.int64) if isinstance(si, range)
               else np.asarray(si, dtype=np.int64))
    seeds = episode_seeds(task.root, task.group, indices)
    n = len(seeds)
    errors: list[str | None] = [None] * n
    try:
        columns = _summary_columns(fn(deep_copy(task.scenario), seeds.tolist(), task.mode), n)
    except Exception:
        columns = {k: np.full(n, np.nan) for k in SUMMARY_FIELDS}
        for j, seed in enumerate(seeds.tolist()):
            try:
                one = _summary_columns(fn(deep_copy(task.scenario), [seed], task.mode), 1)
            except Exception as err:
                errors[j] = _error_text(err)
            else:
                for k in SUMMARY_FIELDS:
                    columns[k][j] = one[k][0]
    return _task_table(task, indices, seeds, columns, errors)


def _repeat(pa: Any, value: Any, n: int, type: Any = None) -> Any:
    """`pa.array([value] * n, type)` without the Python list: one value, repeated (the same array)."""
    one = pa.array([value], type=type)
    return one.take(pa.array(np.zeros(n, dtype=np.int64)))


def _task_table(task: Task, indices: NDArray[np.int64], seeds: NDArray[np.int64],
                columns: dict[str, NDArray[np.float64]], errors: list[str | None]) -> Any:
    """The shard columns of a task (axis values, keys, summaries, error) as a pyarrow Table."""
    import pyarrow as pa

    n = len(indices)
    data: dict[str, Any] = {key: _repeat(pa, value, n) for key, value in task.axis_values.items()}
    data["cell"] = pa.array(np.full(n, task.cell, dtype=np.int64))
    data["seed_index"] = pa.array(indices)
    data["seed"] = pa.array(seeds)
    data["mode"] = _repeat(pa, task.mode, n, pa.string())
    for k in SUMMARY_FIELDS:
        col = columns[k]
        missing = np.isnan(col)
        if k in INT_SUMMARY_FIELDS:
            data[k] = pa.array(np.where(missing, 0.0, col).astype(np.int64), mask=missing)
        else:
            data[k] = pa.array(col, mask=missing)
    data["error"] = pa.array(errors, type=pa.string())
    return pa.table(data)


# --------------------------------------------------------------------------------------------
# Parquet shards
# --------------------------------------------------------------------------------------------


def _arrow_schema(axes: Sequence[Axis]) -> Any:
    import pyarrow as pa

    types = {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64(), "str": pa.string()}
    fields = [pa.field(a.key, types[a.kind]) for a in axes]
    fields += [pa.field("cell", pa.int64()), pa.field("seed_index", pa.int64()), pa.field("seed", pa.int64()),
               pa.field("mode", pa.string())]
    fields += [pa.field(k, pa.int64() if k in INT_SUMMARY_FIELDS else pa.float64()) for k in SUMMARY_FIELDS]
    fields.append(pa.field("error", pa.string()))
    return pa.schema(fields)


@dataclass(frozen=True)
class EncodedShard:
    """A task's rows as the bytes of its Parquet shard, encoded in the worker, with their counts:
    the sweep process only writes the bytes (and a cluster sends ~3x less than the raw columns)."""

    parquet: bytes
    rows: int
    failed: int
    seconds: float = 0.0  # the worker's time for the task (for sizing bundles)


def encode_shard(rows: Any, axes: Sequence[Axis]) -> bytes:
    """Rows (a `run_task` Table, or a sequence of row dicts) as the bytes of a Parquet file with the
    shard schema of `axes`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = _arrow_schema(axes)
    if isinstance(rows, pa.Table):
        table = rows.select(schema.names).cast(schema)
    else:
        table = pa.Table.from_pylist(list(rows), schema=schema)
    sink = pa.BufferOutputStream()
    # dictionary-encode only the columns with few distinct values: trying it on every float column
    # tripled the encoding time
    pq.write_table(table, sink, compression="zstd", use_dictionary=[*(a.key for a in axes), "cell", "mode", "error"])
    return bytes(sink.getvalue())


def run_task_encoded(task: Task) -> EncodedShard:
    """`run_task`, encoded as its shard (what the backends run in the workers)."""
    start = time.perf_counter()
    table = run_task(task)
    return EncodedShard(encode_shard(table, task.axes), table.num_rows,
                        table.num_rows - table.column("error").null_count, time.perf_counter() - start)


Bundle = tuple[Task, ...]


def run_bundle(bundle: Bundle) -> list[EncodedShard | str]:
    """Several tasks in one call (the unit a backend sends to a worker): each task's shard, or the
    error text of a task that raised outside its episodes (an InputError stops the sweep)."""
    out: list[EncodedShard | str] = []
    for task in bundle:
        try:
            out.append(run_task_encoded(task))
        except InputError:
            raise
        except Exception as err:
            out.append(_error_text(err))
    return out


def _outcomes(bundle: Bundle, results: list[EncodedShard | str]) -> Iterator[_Outcome]:
    for task, res in zip(bundle, results, strict=True):
        yield _Outcome(task, None, res) if isinstance(res, str) else _Outcome(task, res)


def write_shard(path: Path, rows: Any, axes: Sequence[Axis]) -> None:
    """Write rows (see `encode_shard`) as one Parquet file atomically (`write_shard_bytes`)."""
    write_shard_bytes(path, encode_shard(rows, axes))


def write_shard_bytes(path: Path, data: bytes) -> None:
    """Write a shard's bytes atomically: a unique temp name in the same folder, fsync, os.replace
    (`fileio.atomic_open`; a full disk is one "disk full" line)."""
    with atomic_open(path, "wb", flag="--out") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _shard_files(out: Path) -> list[Path]:
    """Finished shards only (temp files start with '.' and end in .tmp), in name order."""
    folder = out / SHARDS
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.glob("*.parquet") if not p.name.startswith("."))


def read_manifest(out: str | Path) -> dict[str, Any]:
    """`sweep.json` of a sweep directory, checked for the keys the run and the report use.

    Raises:
        InputError: missing, unreadable, not JSON, or not a sweep manifest (one line naming the file).
    """
    path = Path(out) / MANIFEST
    damaged = "the sweep directory is damaged; use a new --out"
    try:
        data = read_json(path, "a sweep manifest (sweep.json)", f"; {out} is not a sweep output directory")
    except InputError as err:
        raise InputError(f"{err}; {damaged}" if path.exists() else str(err)) from None
    problem = _manifest_problem(data)
    if problem:
        raise InputError(f"{path}: {problem}; {damaged}")
    return dict(data)


def _manifest_problem(data: Any) -> str | None:
    """What is wrong with a parsed sweep.json (None if it has what a sweep directory needs)."""
    if not isinstance(data, dict):
        return f"not a sweep manifest (a JSON {type(data).__name__}, expected an object)"
    definition = data.get("definition")
    if not isinstance(data.get("hash"), str) or not isinstance(definition, dict):
        return "not a sweep manifest (no hash or definition)"
    axes = definition.get("axes")
    if not isinstance(axes, list) or not all(
        isinstance(a, dict) and isinstance(a.get("key"), str) and isinstance(a.get("values"), list)
        and a.get("values") and a.get("kind") in ("bool", "int", "float", "str") for a in axes
    ):
        return "definition.axes: not a list of {key, values, kind} tables"
    spc = definition.get("seeds_per_cell")
    if isinstance(spc, bool) or not isinstance(spc, int) or not 0 < spc <= MAX_EPISODES:
        return f"definition.seeds_per_cell: not a whole number 1..{MAX_EPISODES} (got {short_repr(spc)})"
    if not isinstance(definition.get("paired", []), list):
        return "definition.paired: not a list"
    return None


def _axes_from_manifest(manifest: dict[str, Any]) -> list[Axis]:
    return [Axis(a["key"], tuple(a["values"]), a["kind"], bool(a.get("drawn", False)))
            for a in manifest["definition"]["axes"]]


def _read_shards(out: Path, schema: Any, columns: list[str] | None = None,
                 shape: tuple[int, int] | None = None) -> Any:
    """All shards' rows (cast to `schema`); with `shape` = (n_cells, seeds_per_cell), a shard with
    rows outside the sweep (cell 99 of 4) is refused, naming it."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    want = schema if columns is None else pa.schema([schema.field(c) for c in columns])
    tables = []
    for path in _shard_files(out):
        try:
            table = pq.read_table(path, columns=columns).select(want.names).cast(want)
        except (OSError, KeyError, pa.ArrowInvalid, pa.ArrowNotImplementedError) as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise InputError(f"{path}: unreadable shard ({first}); delete it and run again with --resume") from None
        if shape is not None and table.num_rows:
            for name, n in zip(("cell", "seed_index"), shape, strict=True):
                col = table.column(name)
                lo, hi = pc.min(col).as_py(), pc.max(col).as_py()
                if col.null_count or lo < 0 or hi >= n:
                    raise InputError(
                        f"{path}: rows for {name} {hi if hi >= n else lo}, but the sweep has {name} 0..{n - 1}; "
                        "this shard is not from this sweep: delete it and run again with --resume"
                    )
        tables.append(table)
    if not tables:
        return want.empty_table()
    return pa.concat_tables(tables)


def _dedupe_sorted(table: Any) -> Any:
    """Sort by (cell, seed_index) and keep the first row of each episode key."""
    if table.num_rows == 0:
        return table
    cell = table.column("cell").to_numpy()
    idx = table.column("seed_index").to_numpy()
    if np.all((cell[1:] > cell[:-1]) | ((cell[1:] == cell[:-1]) & (idx[1:] > idx[:-1]))):
        return table  # already sorted without duplicates (shards in name order, no resume overlap): no copy
    order = np.lexsort((idx, cell))  # stable: the first shard (by name) wins a duplicate
    c, i = cell[order], idx[order]
    keep = np.ones(len(order), dtype=bool)
    keep[1:] = (c[1:] != c[:-1]) | (i[1:] != i[:-1])
    return table.take(order[keep])


def read_results(out: str | Path, columns: Sequence[str] | None = None) -> Any:
    """All rows of a sweep directory as a pyarrow Table: one per episode key, sorted by it.

    `columns`: only these (cell and seed_index are always read): less memory for a large sweep.
    """
    out = Path(out)
    manifest = read_manifest(out)
    axes = _axes_from_manifest(manifest)
    shape = (math.prod(len(a.values) for a in axes), int(manifest["definition"]["seeds_per_cell"]))
    wanted = None if columns is None else list(dict.fromkeys(["cell", "seed_index", *columns]))
    return _dedupe_sorted(_read_shards(out, _arrow_schema(axes), columns=wanted, shape=shape))


# --------------------------------------------------------------------------------------------
# Progress
# --------------------------------------------------------------------------------------------


def _hms(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    s = round(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Progress:
    """A one-line progress bar on a text stream: episodes done / total, rate, ETA, failures.

    On a terminal the line is redrawn in place (at most every `interval` s); otherwise a full
    line is printed at most every `log_interval` s, and always at the end.
    """

    def __init__(self, total: int, done: int = 0, stream: TextIO | None = None, interval: float = 0.2,
                 log_interval: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.start_done, self.done, self.failed = total, done, done, 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = interval if self.tty else log_interval
        self.clock = clock
        self.t0 = clock()
        self.last = -math.inf

    def line(self) -> str:
        elapsed = self.clock() - self.t0
        ran = self.done - self.start_done
        rate = ran / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else (0.0 if self.done >= self.total else math.inf)
        frac = self.done / self.total if self.total else 1.0
        width = 24
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        failed = f", {self.failed} failed" if self.failed else ""
        return (f"sweep [{bar}] {self.done}/{self.total} episodes {100 * frac:5.1f}%  "
                f"{rate:.1f} ep/s  ETA {_hms(eta)}{failed}")

    def update(self, episodes: int, failed: int = 0, force: bool = False) -> None:
        self.done += episodes
        self.failed += failed
        now = self.clock()
        if force or now - self.last >= self.interval:
            self.last = now
            self.stream.write(("\r" + self.line() + "\x1b[K") if self.tty else self.line() + "\n")
            self.stream.flush()

    def close(self) -> None:
        self.update(0, force=not self.tty)
        if self.tty:
            self.stream.write("\r" + self.line() + "\x1b[K\n")
            self.stream.flush()


# --------------------------------------------------------------------------------------------
# Backends
# --------------------------------------------------------------------------------------------


def _watch_parent(parent: int) -> None:  # pragma: no cover - runs in worker processes
    """Exit a worker when the sweep process is gone (e.g. SIGKILLed), instead of lingering."""
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(1)


def _worker_init(parent: int) -> None:  # pragma: no cover - runs in worker processes
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


class SweepInterrupted(RuntimeError):
    """The executor failed (a worker process died, the scheduler went away); resume to finish."""


@dataclass
class _Outcome:
    task: Task
    shard: EncodedShard | None  # None if the executor lost the task
    error: str | None = None


class _Serial:
    """workers = 1: run the bundles in this process, one after the other."""

    def run(self, next_bundle: Callable[[], Bundle | None]) -> Iterator[_Outcome]:
        while (bundle := next_bundle()) is not None:
            yield from _outcomes(bundle, run_bundle(bundle))

    def close(self) -> None:
        return None


class _Pool:
    """ProcessPoolExecutor with the spawn context (safe with MuJoCo/OpenGL state), a bounded window."""

    def __init__(self, workers: int) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.window = 2 * workers + 1
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_worker_init, initargs=(os.getpid(),))

    def run(self, next_bundle: Callable[[], Bundle | None]) -> Iterator[_Outcome]:
        from concurrent.futures import FIRST_COMPLETED, Future, wait
        from concurrent.futures.process import BrokenProcessPool

        pending: dict[Future[list[EncodedShard | str]], Bundle] = {}
        exhausted = False
        try:
            while True:
                while not exhausted and len(pending) < self.window:
                    bundle = next_bundle()
                    if bundle is None:
                        exhausted = True
                        break
                    pending[self.pool.submit(run_bundle, bundle)] = bundle
                if not pending:
                    return
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(done, key=lambda f: pending[f][0].name):
                    bundle = pending.pop(fut)
                    try:
                        results = fut.result()
                    except (InputError, BrokenProcessPool):
                        raise
                    except Exception as err:
                        results = [_error_text(err)] * len(bundle)
                    yield from _outcomes(bundle, results)
        except BrokenProcessPool as err:
            raise SweepInterrupted(
                f"a worker process died ({err}); the rows written so far are kept: run again with --resume "
                "(an episode that crashes its process, e.g. a segfault, can be found with --workers 1)"
            ) from None

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


DASK_CONFIG: dict[str, Any] = {
    # The nanny gives workers MALLOC_TRIM_THRESHOLD_=65536, which turns off glibc's adaptive mmap
    # threshold: every numpy array above 128 kB is then a fresh mmap + page faults, and numpy-heavy
    # episodes ran 1.5-2x slower than in a process pool.
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # The statistical profiler samples every worker's stacks every 10 ms: no use for a sweep.
    "distributed.worker.profile.enabled": False,
    # The sweep keeps only ~2 tasks per worker in flight, so stealing has nothing to balance.
    "distributed.scheduler.work-stealing": False,
    "distributed.scheduler.active-memory-manager.start": False,
    # Periodic housekeeping wakes every process's event loop (and takes the GIL from the task)
    # every 20-500 ms by default; a sweep does not need it that often.
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
}
"""Dask settings for sweep throughput. The LocalCluster gets them; give workers started with `dask
worker` the same in a Dask config file (README, "On a Dask cluster"). Together worth ~10-15 % on a
loaded 2-core machine (`scripts/bench_sweep.py`)."""


class _Dask:
    """The same tasks on dask.distributed: `Client(address)` or a loopback LocalCluster."""

    def __init__(self, workers: int, scheduler: str | None) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise InputError("--backend dask needs dask.distributed: pip install 'jahir-sim[dask]'") from None
        import dask

        self.cluster = None
        self._config = dask.config.set(DASK_CONFIG)
        try:
            self._connect(workers, scheduler, Client, LocalCluster)
        except BaseException:
            self._config.__exit__(None, None, None)
            raise
        self.window = 2 * max(workers, len(self.client.scheduler_info(n_workers=-1).get("workers", {})), 1) + 1
        self.token = uuid.uuid4().hex[:8]

    def _connect(self, workers: int, scheduler: str | None, Client: Any, LocalCluster: Any) -> None:
        if scheduler is None:
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                        dashboard_address=None, worker_dashboard_address=None)
            # results straight from the workers, not relayed through the scheduler (all on loopback)
            self.client = Client(self.cluster, direct_to_workers=True)
        else:
            try:
                self.client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
            except (OSError, ValueError, TypeError) as err:
                raise InputError(f"--scheduler {scheduler}: cannot connect ({err}); is `dask scheduler` running "
                                 "there and reachable? (expected e.g. tcp://10.0.0.5:8786)") from None

    def run(self, next_bundle: Callable[[], Bundle | None]) -> Iterator[_Outcome]:
        from distributed import as_completed

        pending: dict[str, Bundle] = {}

        def submit() -> Any:
            bundle = next_bundle()
            if bundle is None:
                return None
            key = f"jahir-sweep-{self.token}-{bundle[0].name}"
            pending[key] = bundle
            return self.client.submit(run_bundle, bundle, key=key, pure=False, retries=0)

        first = [f for f in (submit() for _ in range(self.window)) if f is not None]
        if not first:
            return
        queue = as_completed(first)
        for fut in queue:
            bundle = pending.pop(fut.key)
            try:
                results = fut.result()
            except InputError:
                raise
            except Exception as err:
                results = [_error_text(err)] * len(bundle)
            yield from _outcomes(bundle, results)
            fut.release()
            nxt = submit()
            if nxt is not None:
                queue.add(nxt)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        self._config.__exit__(None, None, None)


# --------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------


@dataclass
class SweepReport:
    """What a run did: counts, and the tasks the executor lost (no rows; rerun with --resume)."""

    out: Path
    total: int
    skipped: int
    ran: int
    failed_episodes: int
    lost_tasks: list[str] = field(default_factory=list)
    seconds: float = 0.0


def _check_out(out: Path, plan: SweepPlan, episode_fn: str, resume: bool) -> bool:
    """Refuse an unusable --out (nothing is written); True if it is new or empty."""
    manifest_path = out / MANIFEST
    digest = plan.digest()
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory; choose a new --out")
    check_output_dir(out, "--out")  # below a file, read-only, not writable: before anything is made
    # the lock and a manifest temp file alone are what a run killed while starting leaves: treat as empty
    nonempty = out.is_dir() and any(not _startup_litter(p.name) for p in out.iterdir())
    if nonempty and not resume:
        raise InputError(f"--out {out}: directory is not empty; add --resume to continue the sweep in it, "
                         "or choose a new --out directory")
    if nonempty:
        if not manifest_path.exists():
            raise InputError(f"--out {out}: not empty and has no {MANIFEST}, so it is not a sweep directory; "
                             "choose a new --out directory")
        old = read_manifest(out)
        if old.get("hash") != digest:
            raise InputError(
                f"--out {out}: was made from a different sweep ({old.get('source')}, hash {str(old.get('hash'))[:12]}; "
                f"{plan.source} hashes {digest[:12]}); resume only with the same sweep file, or choose a new --out"
            )
        if old.get("episode_fn") != episode_fn:
            raise InputError(f"--out {out}: was made with episode function {old.get('episode_fn')} (now {episode_fn}); "
                             "resume with the same --episode-fn, or choose a new --out")
        return False
    return True


def _startup_litter(name: str) -> bool:
    return name == LOCK or (name.startswith(f".{MANIFEST}.") and name.endswith(".tmp"))


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on the output folder (`out/.sweep.lock`, flock) for the whole run, so
    that a second sweep on the same --out is refused instead of mixing its files into this one."""
    import fcntl

    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as err:
        raise InputError(f"--out {out}: cannot create the folder or its lock ({err.strerror}); "
                         "choose a writable --out") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(f"--out {out}: another sweep is running in this folder; wait for it to finish "
                             "(then --resume), or choose another --out") from None
        yield
    finally:
        os.close(fd)


def _init_out(out: Path, plan: SweepPlan, episode_fn: str, fresh: bool) -> None:
    """Write the manifest of a new sweep directory, or tidy up a resumed one."""
    if not fresh:
        (out / SHARDS).mkdir(exist_ok=True)
        for tmp in (out / SHARDS).glob(".*.tmp"):
            tmp.unlink(missing_ok=True)  # a shard half-written when the last run was killed
        return
    manifest_path = out / MANIFEST
    out.mkdir(parents=True, exist_ok=True)
    manifest = {
        "hash": plan.digest(),
        "source": plan.source,
        "description": plan.description,
        "episode_fn": episode_fn,
        "batch_size": plan.batch_size,
        "n_cells": plan.n_cells,
        "n_episodes": plan.n_episodes,
        "seeding": "SeedSequence(seed, spawn_key=(*sha256_words(non-paired axis values), seed_index)) "
                   "-> generate_state(1, uint64)[0] >> 1",
        "definition": plan.definition(),
    }
    with atomic_open(manifest_path, flag="--out") as fh:  # a unique temp name, renamed into place
        fh.write(json.dumps(manifest, indent=1, default=str) + "\n")
    (out / SHARDS).mkdir(exist_ok=True)  # first the manifest, then shards/: a killed start is resumable


def _done_mask(out: Path, plan: SweepPlan) -> Any:
    """Boolean (n_cells, seeds_per_cell): which episodes already have a row."""
    done = np.zeros((plan.n_cells, plan.seeds_per_cell), dtype=bool)
    table = _read_shards(out, _arrow_schema(plan.axes), ["cell", "seed_index"],
                         shape=(plan.n_cells, plan.seeds_per_cell))
    if table.num_rows:
        done[table.column("cell").to_numpy(), table.column("seed_index").to_numpy()] = True
    return done


def _tasks(plan: SweepPlan, episode_fn: str, done: Any) -> Iterator[Task]:
    for cell, values in plan.cells():
        todo = np.flatnonzero(~done[cell])
        if todo.size == 0:
            continue
        scenario = plan.scenario(cell)
        group = plan.seed_group(cell)
        for start in range(0, todo.size, plan.batch_size):
            part = todo[start : start + plan.batch_size]
            first, last = int(part[0]), int(part[-1])
            chunk = range(first, last + 1) if last - first == part.size - 1 else tuple(part.tolist())
            yield Task(episode_fn, cell, values, scenario, plan.seed, group, chunk, plan.mode,
                       tuple(a.kind for a in plan.axes))


class _Bundler:
    """Hands out the tasks in bundles of about `target` seconds of work each, sized from the
    measured cost of the tasks finished so far (one task at a time until there is a measurement).

    A bundle is what a backend sends to a worker: a Dask task costs ~10 ms of CPU in the scheduler,
    client and worker, which would dominate a sweep of many small timing-mode tasks (~25 µs per
    episode). Bundles never take more than 1/(2·workers) of the episodes left, so every worker has
    work until the end. Shards stay one per task.
    """

    def __init__(self, tasks: Iterator[Task], remaining: int, workers: int, target: float = 0.5) -> None:
        self.tasks, self.remaining, self.workers, self.target = tasks, remaining, workers, target
        self.seconds = 0.0
        self.episodes = 0
        self._next: Task | None = next(tasks, None)

    def observe(self, shard: EncodedShard | None) -> None:
        if shard is not None and shard.rows:
            self.seconds += shard.seconds
            self.episodes += shard.rows

    def __call__(self) -> Bundle | None:
        if self._next is None:
            return None
        want = 1.0
        if self.episodes and self.seconds > 0:
            want = min(self.target * self.episodes / self.seconds, self.remaining / (2 * self.workers))
        bundle: list[Task] = []
        n = 0
        while self._next is not None and (not bundle or n + len(self._next.seed_indices) <= want):
            bundle.append(self._next)
            n += len(self._next.seed_indices)
            self._next = next(self.tasks, None)
        self.remaining -= n
        return tuple(bundle)


def run_sweep(
    plan: SweepPlan,
    out: str | Path,
    *,
    workers: int = 1,
    backend: Literal["process", "dask"] = "process",
    scheduler: str | None = None,
    resume: bool = False,
    episode_fn: str = DEFAULT_EPISODE_FN,
    progress: TextIO | None = None,
    report: bool = True,
) -> SweepReport:
    """Run (or resume) a sweep into `out`; then write the summary table and plots.

    Args:
        plan: the validated sweep (`load_sweep`).
        out: the output directory (new or empty, or a previous run of the same sweep with `resume`).
        workers: worker processes (process backend; 1 runs in this process) or LocalCluster workers.
        backend: "process" (ProcessPoolExecutor, spawn) or "dask" (dask.distributed).
        scheduler: a Dask scheduler address (tcp://host:8786); None starts a loopback LocalCluster.
        resume: skip episodes that already have rows in `out`.
        episode_fn: "module:function" of the EpisodeFn.
        progress: stream for the progress bar (default stderr).
        report: write summary.csv, summary.md and plots/ at the end.
    """
    out = Path(out)
    if workers < 1:
        raise InputError(f"--workers: must be ≥ 1 (got {workers})")
    if scheduler is not None and backend != "dask":
        raise InputError(f"--scheduler {scheduler}: only with --backend dask")
    resolve_episode_fn(episode_fn)  # fail fast, in this process, with a clear message
    if backend not in ("process", "dask"):
        raise InputError(f"--backend: must be process or dask (got {backend!r})")
    _check_out(out, plan, episode_fn, resume)
    if episode_fn == DEFAULT_EPISODE_FN:
        check_cells(plan)  # every cell a valid scenario, before anything runs or is created
    runner: _Serial | _Pool | _Dask
    if backend == "dask":
        runner = _Dask(workers, scheduler)  # connect before writing anything: a typo leaves no directory
    else:
        runner = _Serial() if workers == 1 else _Pool(workers)
    closed = False
    try:
        with _locked(out):
            fresh = _check_out(out, plan, episode_fn, resume)  # again, under the lock
            try:
                result = _run_locked(plan, out, runner, workers, episode_fn, fresh, progress)
            finally:
                closed = True
                runner.close()
            if report:
                from jahir_sim.sweep_report import write_report

                write_report(out)
    finally:
        if not closed:
            runner.close()
    return result


def _run_locked(plan: SweepPlan, out: Path, runner: _Serial | _Pool | _Dask, workers: int, episode_fn: str,
                fresh: bool, progress: TextIO | None) -> SweepReport:
    """The run proper, with `out` locked: the manifest, then the tasks not yet done, shard by shard."""
    t0 = time.monotonic()
    _init_out(out, plan, episode_fn, fresh)
    done = _done_mask(out, plan)
    skipped = int(done.sum())
    bar = Progress(plan.n_episodes, skipped, stream=progress)
    result = SweepReport(out, plan.n_episodes, skipped, 0, 0)
    try:
        bundler = _Bundler(_tasks(plan, episode_fn, done), plan.n_episodes - skipped, workers)
        for outcome in runner.run(bundler):
            bundler.observe(outcome.shard)
            shard = outcome.shard
            if shard is None:
                result.lost_tasks.append(f"{outcome.task.name}: {outcome.error}")
                continue
            write_shard_bytes(out / SHARDS / f"{outcome.task.name}.parquet", shard.parquet)
            result.ran += shard.rows
            result.failed_episodes += shard.failed
            bar.update(shard.rows, shard.failed)
    finally:
        bar.close()
    result.seconds = time.monotonic() - t0
    return result
