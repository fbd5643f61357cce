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
inside worker processes), default `jahir_sim.episode:run_batch`. It receives the base scenario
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
and `plots/` (see `jahir_sim.sweep.report`). `read_results(DIR)` gives one row per episode,
deduplicated and sorted by episode key, whatever the workers, backend or interruptions.

The package, top down (each module imports only those below it):
- `run`: `run_sweep`, the run with the output directory locked;
- `backends`: where tasks run (this process, a process pool, dask.distributed), in bundles;
- `report`: summary.csv, summary.md and plots/ of a finished directory (`write_report`);
- `progress`: the progress bar;
- `tasks`: the episode function and a task's rows, run and encoded in a worker;
- `store`: the output directory (manifest, shards, lock) and `read_results`;
- `plan`: the sweep file, its axes, cells and seeds.
"""

from jahir_sim.sweep.backends import DASK_CONFIG, SweepInterrupted
from jahir_sim.sweep.plan import (
    INT_SUMMARY_FIELDS,
    KEY_COLUMNS,
    SweepPlan,
    check_cells,
    episode_seed,
    episode_seeds,
    load_sweep,
    plan_from_data,
)
from jahir_sim.sweep.progress import Progress
from jahir_sim.sweep.run import SweepReport, run_sweep
from jahir_sim.sweep.store import encode_shard, read_manifest, read_results, write_shard, write_shard_bytes
from jahir_sim.sweep.tasks import (
    DEFAULT_EPISODE_FN,
    EncodedShard,
    EpisodeFn,
    Task,
    resolve_episode_fn,
    run_task,
    run_task_encoded,
)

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
    "SweepReport",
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
