"""The generation runner every generator shares: seeding, splits, workers, shards, resume.

Determinism: image ``i`` comes from ``default_rng([seed, i])`` and the generator's
dataset-level *plan* (e.g. which images are complex-occlusion images), itself a pure
function of ``(num, seed)``. So the bytes of a dataset do not depend on ``--workers``,
on ``--shard k/N`` (merged back in order) or on an interruption followed by ``--resume``.

Flow: prepare ``out`` (refusing an occupied folder without ``--resume``/``--overwrite``) →
for each index, generate a :class:`~clutterkit.dataset.Sample`, write its PNGs and a small
part file ``out/.parts/000042.json`` (the part last, so it marks the image done) → stream the
parts into the COCO files → write the card → validate → remove the parts.
"""

from __future__ import annotations

import ctypes
import json
import multiprocessing
import os
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from clutterkit.config import to_dict
from clutterkit.dataset import (
    MANIFEST,
    SPLITS,
    Sample,
    image_stem,
    make_manifest,
    utc_now,
    validate,
    write_annotations,
    write_sample,
)
from clutterkit.errors import UserError
from clutterkit.outdir import atomic_write_json
from clutterkit.rng import assign_exact, image_rng

PARTS = ".parts"
RUN_STATE = ".run.json"


class Generator(Protocol):
    """What a generator provides to the runner (see ``synth/plants.py`` for one)."""

    name: str
    config: Any  # the generator's config dataclass

    def categories(self) -> list[dict]:
        """COCO categories (ids from 1, with ``isthing``), things and stuff."""

    def plan(self, num: int, seed: int) -> Sequence[dict]:
        """Per-index dataset-level decisions, a pure function of ``(num, seed)``."""

    def generate(self, index: int, rng, plan: dict) -> Sample:
        """Make image ``index`` from ``rng`` (``default_rng([seed, index])``) and its plan."""


@dataclass
class RunOptions:
    """Runner flags shared by every ``clutterkit synth`` command."""

    out: Path
    num: int = 200
    seed: int = 0
    workers: int = 1
    shard: tuple[int, int] | None = None  # (k, N), 1 <= k <= N: the k-th contiguous block
    resume: bool = False
    overwrite: bool = False
    split_ratios: tuple[float, float, float] = (8.0, 1.0, 1.0)
    progress: bool = True
    backend: str = "local"  # "local": this machine's processes; "ray": Ray tasks (ray_backend.py)
    address: str | None = None  # ray only: None starts a local Ray; "auto", "ray://HOST:PORT"


@dataclass
class RunSummary:
    """What a run did; ``line()`` is the one-line summary the CLI prints."""

    out: Path
    images: int
    instances: int
    seconds: float
    per_split: dict[str, int]
    flagged: list[str] = field(default_factory=list)  # images outside their targets

    @property
    def images_per_s(self) -> float:
        return self.images / self.seconds if self.seconds > 0 else float("inf")

    def line(self) -> str:
        flagged = f"; {len(self.flagged)} image(s) missed their targets (see card)" if self.flagged else ""
        return (f"wrote {self.images} images ({self.instances} instances; "
                f"train/val/test {self.per_split['train']}/{self.per_split['val']}/"
                f"{self.per_split['test']}) to {self.out} in {self.seconds:.1f} s "
                f"({self.images_per_s:.2f} images/s){flagged}; card: {self.out / 'card.md'}")


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """``"k/N"`` → ``(k, N)`` with 1 ≤ k ≤ N; None passes through."""
    if text is None:
        return None
    try:
        k, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise UserError(f"--shard {text!r}: expected k/N, e.g. --shard 1/4") from None
    if not 1 <= k <= n:
        raise UserError(f"--shard {text!r}: need 1 <= k <= N")
    return k, n


def shard_indices(num: int, shard: tuple[int, int] | None) -> range:
    """The indices of shard ``(k, N)``: the k-th of N contiguous, near-equal blocks."""
    if shard is None:
        return range(num)
    k, n = shard
    return range((k - 1) * num // n, k * num // n)


def prepare_out(out: Path, *, resume: bool, overwrite: bool, state: dict) -> tuple[set[int], str]:
    """Make ``out`` ready; return the indices already done (resume) and the run's start time.

    An existing non-empty folder needs ``resume`` (same generator, config, seed, num and
    shard) or ``overwrite`` (only a clutterkit dataset or an unfinished run is deleted).
    """
    if resume and overwrite:
        raise UserError("--resume and --overwrite exclude each other: pick one")
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    occupied = out.is_dir() and any(out.iterdir())
    if not occupied:
        if resume:
            raise UserError(f"--resume: {out} holds no run to resume")
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / RUN_STATE, state)
        return set(), state["created"]
    ours = (out / RUN_STATE).is_file() or (out / MANIFEST).is_file()
    if overwrite:
        if not ours:
            raise UserError(f"--overwrite: {out} is not a clutterkit dataset; refusing to delete "
                            "it (choose an empty or new --out)")
        shutil.rmtree(out)
        out.mkdir(parents=True)
        atomic_write_json(out / RUN_STATE, state)
        return set(), state["created"]
    if not resume:
        raise UserError(f"--out {out}: folder exists and is not empty; pass --resume to continue "
                        "it or --overwrite to replace it")
    if not (out / RUN_STATE).is_file():
        if (out / MANIFEST).is_file():
            raise UserError(f"--resume: {out} is a finished dataset; nothing to resume")
        raise UserError(f"--resume: {out} holds no unfinished clutterkit run")
    previous = json.loads((out / RUN_STATE).read_text())
    for key in ("generator", "config", "seed", "num", "shard", "split_ratios"):
        if previous.get(key) != state.get(key):
            raise UserError(f"--resume: {out} was started with a different {key} "
                            f"({previous.get(key)!r}, now {state.get(key)!r})")
    done = {int(path.stem) for path in (out / PARTS).glob("*.json")}
    return done, previous["created"]


_MALLOC_TUNED = False  # keep_freed_memory has run in this process


def keep_freed_memory() -> None:
    """Ask glibc's allocator to keep freed memory for reuse (Linux; elsewhere a no-op).

    Every image allocates tens of MB of short-lived arrays (frames, masks, id maps, PNG
    buffers). By default glibc hands each freed block of 128 KB or more back to the kernel,
    so the next one arrives as fresh pages that fault on first touch: about 3 ms of a 640 px
    plant image. With blocks up to 32 MB served from the heap and the heap trimmed only
    above 256 MB, freed pages are reused. Peak memory stays what the live arrays need.
    """
    global _MALLOC_TUNED
    if _MALLOC_TUNED or not sys.platform.startswith("linux"):
        return
    _MALLOC_TUNED = True
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:  # not glibc (e.g. musl): leave the allocator alone
        return
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's mallopt parameter numbers
    libc.mallopt(m_mmap_threshold, 32 << 20)
    libc.mallopt(m_trim_threshold, 256 << 20)

# Worker state: set once per process by _init_worker, read by _generate_one.
_WORKER: dict[str, Any] = {}


def _init_worker(generator: Generator, out: Path, seed: int, plan: Sequence[dict],
                 splits: Sequence[str]) -> None:
    keep_freed_memory()  # spawned workers start with the default allocator settings
    _WORKER.update(generator=generator, out=out, seed=seed, plan=plan, splits=splits)
    setup = getattr(generator, "setup", None)
    if callable(setup):
        setup()


def _generate_one(index: int) -> tuple[int, int, list[str]]:
    w = _WORKER
    sample = w["generator"].generate(index, image_rng(w["seed"], index), w["plan"][index])
    part = write_sample(w["out"], index, w["splits"][index], sample)
    atomic_write_json(w["out"] / PARTS / f"{image_stem(index)}.json", part, compact=True)
    flags = [f"{image_stem(index)}: {f}" for f in sample.fields.get("flags", [])]
    return index, len(part["annotations"]), flags


def _parts(out: Path, indices: Sequence[int]):
    for index in indices:
        yield json.loads((out / PARTS / f"{image_stem(index)}.json").read_text())


def run(generator: Generator, options: RunOptions,
        on_progress: Callable[[int, int], None] | None = None) -> RunSummary:
    """Generate a dataset (or one shard of it) into ``options.out``; see the module doc."""
    if options.num < 1:
        raise UserError(f"--num {options.num}: need at least 1 image")
    if options.workers < 1:
        raise UserError(f"--workers {options.workers}: need at least 1")
    if options.backend not in ("local", "ray"):
        raise UserError(f"--backend {options.backend!r}: expected local or ray")
    if options.address is not None and options.backend != "ray":
        raise UserError(f"--address {options.address}: only with --backend ray")
    if options.backend == "ray":  # a missing Ray fails in one line, before --out is touched
        from clutterkit.synth.ray_backend import import_ray

        import_ray()
    out = Path(options.out)
    config = to_dict(generator.config)
    shard_text = f"{options.shard[0]}/{options.shard[1]}" if options.shard else None
    state = {"generator": generator.name, "config": config, "seed": options.seed,
             "num": options.num, "shard": shard_text,
             "split_ratios": list(options.split_ratios), "created": utc_now()}
    # The plan may refuse the settings (e.g. --num vs a per-class count): ask before --out.
    plan = generator.plan(options.num, options.seed)
    labels = assign_exact(options.num, list(options.split_ratios), options.seed, "split")
    splits = [SPLITS[k] for k in labels]
    done, created = prepare_out(out, resume=options.resume, overwrite=options.overwrite, state=state)
    (out / PARTS).mkdir(exist_ok=True)
    start = time.perf_counter()
    indices = list(shard_indices(options.num, options.shard))
    todo = [i for i in indices if i not in done]
    flagged: list[str] = []
    progress = _progress_bar(options.progress, len(indices), len(indices) - len(todo))
    with progress as bar:
        if options.backend == "ray" and todo:
            from contextlib import closing

            from clutterkit.synth.ray_backend import generate_on_ray

            with closing(generate_on_ray(generator, out, options.seed, plan, splits, todo,
                                         address=options.address,
                                         num_cpus=options.workers)) as results:
                _consume(results, bar, flagged, on_progress)
        elif options.workers == 1 or len(todo) <= 1:
            _init_worker(generator, out, options.seed, plan, splits)
            results = map(_generate_one, todo)
            _consume(results, bar, flagged, on_progress)
        else:
            context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
            with ProcessPoolExecutor(options.workers, mp_context=context,
                                     initializer=_init_worker,
                                     initargs=(generator, out, options.seed, plan, splits)) as pool:
                chunk = 2  # small chunks, so that both workers finish at nearly the same time
                _consume(pool.map(_generate_one, todo, chunksize=chunk), bar, flagged, on_progress)
    # Flags of images done before an interruption are read back from their parts.
    flagged = sorted(set(flagged) | _flags_of(out, [i for i in indices if i in done]))
    counts = {s: sum(1 for i in indices if splits[i] == s) for s in SPLITS}
    extra = {"shard": shard_text, "num_total": options.num} if shard_text else {}
    manifest = make_manifest(generator.name, config, options.seed, generator.categories(),
                             counts, created=created, split_ratios=list(options.split_ratios),
                             **extra)
    from clutterkit.synth.card import CardStats, write_card

    stats = CardStats(manifest)
    n_instances = 0
    def parts_with_stats():
        nonlocal n_instances
        for part in _parts(out, indices):
            stats.add(part)
            n_instances += len(part["annotations"])
            yield part
    write_annotations(out, manifest, parts_with_stats())
    write_card(out, manifest, stats)
    # write_sample checked each panoptic array before encoding it: no need to re-read PNGs.
    validate(out, workers=options.workers, panoptic_pixels=False)
    shutil.rmtree(out / PARTS)
    (out / RUN_STATE).unlink()
    seconds = time.perf_counter() - start
    return RunSummary(out, len(indices), n_instances, seconds, counts, flagged)


def _flags_of(out: Path, indices: Sequence[int]) -> set[str]:
    found = set()
    for part in _parts(out, indices):
        for f in part["image"].get("flags", []):
            found.add(f"{image_stem(part['index'])}: {f}")
    return found


def _consume(results, bar, flagged: list[str], on_progress) -> None:
    for index, _n, flags in results:
        flagged.extend(flags)
        bar.advance()
        if on_progress is not None:
            on_progress(index, len(flagged))


class _Bar:
    """A rich progress bar, or nothing when progress is off (tests, piped output)."""

    def __init__(self, enabled: bool, total: int, completed: int):
        self.enabled, self.total, self.completed = enabled, total, completed
        self._progress = None

    def __enter__(self):
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._progress = Progress("[progress.description]{task.description}", BarColumn(),
                                      MofNCompleteColumn(), TimeElapsedColumn(),
                                      TimeRemainingColumn(), transient=False)
            self._progress.__enter__()
            self._task = self._progress.add_task("generating", total=self.total,
                                                 completed=self.completed)
        return self

    def advance(self) -> None:
        if self._progress is not None:
            self._progress.advance(self._task)

    def __exit__(self, *exc):
        if self._progress is not None:
            self._progress.__exit__(*exc)
        return False


def _progress_bar(enabled: bool, total: int, completed: int) -> _Bar:
    return _Bar(enabled, total, completed)
