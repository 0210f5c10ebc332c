"""The generation runner every generator shares: seeding, splits, workers, shards, resume.

Determinism: image ``i`` comes from ``default_rng([seed, i])`` and the generator's
dataset-level *plan* (e.g. which images are complex-occlusion images), itself a pure
function of ``(num, seed)``. So the bytes of a dataset do not depend on ``--workers``,
on ``--shard k/N`` (merged back in order) or on an interruption followed by ``--resume``.

Flow: check every setting and, for ``--resume``, the run state in ``out`` → claim ``out``
through :func:`clutterkit.outdir.claim_dir` (kind ``dataset``; ``--overwrite`` deletes only
what a clutterkit dataset run wrote, a second run into ``out`` meanwhile fails on its lock)
→ for each index, generate a :class:`~clutterkit.dataset.Sample`, write its PNGs and a small
part file ``out/.parts/000042.json`` (the part last, so it marks the image done) → stream the
parts into the COCO files → write the card → validate → remove the parts.

Pool workers die with the runner: each asks Linux to kill it when its parent exits
(``PR_SET_PDEATHSIG``), so killing the main process never leaves workers writing images.
"""

from __future__ import annotations

import ctypes
import json
import math
import multiprocessing
import os
import re
import shutil
import signal
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import closing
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
    write_annotations,
    write_sample,
)
from clutterkit.errors import UserError
from clutterkit.options import MAX_IMAGES, MAX_WORKERS
from clutterkit.outdir import atomic_write_json, check_dir, claim_dir
from clutterkit.progress import ProgressBar
from clutterkit.rng import assign_splits, image_rng
from clutterkit.synth.card import CardStats, write_card
from clutterkit.synth.ray_backend import check_ray, generate_on_ray
from clutterkit.validate import validate

PARTS = ".parts"
RUN_STATE = ".run.json"
DATASET_KIND = "dataset"
"""The ``outdir`` kind of a dataset folder (generators, ``synth merge``, ``augment``)."""
DATASET_OUTPUTS = (MANIFEST, "images", "depth", "depth_raw", "fused", "panoptic",
                   "annotations", "card.md", PARTS, RUN_STATE)
"""The top-level names a dataset run writes, so the only ones ``--overwrite`` deletes."""
_PART_NAME = re.compile(r"\d{6,}\.json")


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

    def manifest_fields(self) -> dict:
        """Dataset-level records for ``dataset.json`` beside the config (e.g. the plants'
        ``sources``, the YCB ``objects``); JSON-able, ``{}`` when there are none."""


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


def dataset_legacy(out: Path) -> str:
    """The file that marks ``out`` as a dataset folder written before outdir markers: an
    unfinished run's ``.run.json``, else a finished dataset's manifest."""
    return RUN_STATE if (Path(out) / RUN_STATE).is_file() else MANIFEST


def resume_state(out: Path, state: dict, indices: Sequence[int]) -> tuple[set[int], str]:
    """For ``--resume``: the indices already done in ``out`` and the run's start time.

    Read-only; refuses (one line) a finished dataset, a run started with other settings
    (generator, config, seed, num, shard, splits), an unreadable run state, and anything in
    ``.parts/`` that is not a part file of one of ``indices``.
    """
    path = out / RUN_STATE
    if not path.is_file():
        if (out / MANIFEST).is_file():
            raise UserError(f"--resume: {out} is a finished dataset; nothing to resume")
        raise UserError(f"--resume: {out} holds no unfinished clutterkit run")
    try:
        previous = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise UserError(f"--resume: {path}: unreadable run state ({err}); start again with "
                        "--overwrite") from None
    if not isinstance(previous, dict):
        raise UserError(f"--resume: {path}: not a run state clutterkit wrote; start again "
                        "with --overwrite")
    for key in ("generator", "config", "seed", "num", "shard", "split_ratios"):
        if previous.get(key) != state.get(key):
            raise UserError(f"--resume: {out} was started with a different {key} "
                            f"({_short(previous.get(key))}, now {_short(state.get(key))})")
    if not isinstance(previous.get("created"), str):
        raise UserError(f"--resume: {path}: no start time; not a run state clutterkit wrote")
    return done_indices(out, indices), previous["created"]


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def done_indices(out: Path, indices: Sequence[int]) -> set[int]:
    """Indices whose part file exists in ``out/.parts`` (each must be one of ``indices``).

    Temp files of an interrupted atomic write (``.000042.json.*.tmp``) are skipped; any
    other name, or a part of an index outside ``indices``, is a one-line error.
    """
    folder = out / PARTS
    if not folder.is_dir():
        return set()
    wanted = set(indices)
    done = set()
    for path in sorted(folder.iterdir()):
        if path.name.startswith(".") and path.name.endswith(".tmp"):
            continue
        if not _PART_NAME.fullmatch(path.name) or not path.is_file():
            raise UserError(f"--resume: {path}: not a part file of this run (expected "
                            "NNNNNN.json); move it away and resume again")
        index = int(path.name[:-5])
        if index not in wanted:
            raise UserError(f"--resume: {path}: image {index} is not one of this run's "
                            f"{len(wanted)} images; move it away and resume again")
        done.add(index)
    return done


def remove_interrupted_writes(out: Path) -> None:
    """Delete the temp files of atomic writes a killed run left in ``out``'s image folders.

    :func:`clutterkit.outdir.atomic_write` names them ``.<file>.<random>.tmp`` beside their
    target; nothing else in a dataset folder starts with a dot and ends with ``.tmp``.
    """
    for name in DATASET_OUTPUTS:
        folder = out / name
        if not folder.is_dir() or folder.is_symlink():
            continue
        for path in folder.iterdir():
            if path.name.startswith(".") and path.name.endswith(".tmp") and path.is_file():
                path.unlink(missing_ok=True)


def keep_freed_memory() -> None:
    """Ask glibc's allocator to keep freed memory for reuse (Linux; elsewhere a no-op).

    Every image allocates tens of MB of short-lived arrays (frames, masks, id maps, PNG
    buffers). By default glibc hands each freed block of 128 KB or more back to the kernel,
    so the next one arrives as fresh pages that fault on first touch: about 3 ms of a 640 px
    plant image. With blocks up to 32 MB served from the heap and the heap trimmed only
    above 256 MB, freed pages are reused. Peak memory stays what the live arrays need.
    Setting the same values again is harmless, so no "already done" flag is kept.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:  # not glibc (e.g. musl): leave the allocator alone
        return
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's mallopt parameter numbers
    libc.mallopt(m_mmap_threshold, 32 << 20)
    libc.mallopt(m_trim_threshold, 256 << 20)


def _start_method() -> str:
    """The worker pool's start method: ``fork`` on POSIX, except in a process where Ray is
    initialised (its gRPC threads do not survive a fork: a forked child crashed while
    collecting garbage), and ``spawn`` elsewhere."""
    ray = sys.modules.get("ray")
    if os.name != "posix" or (ray is not None and ray.is_initialized()):
        return "spawn"
    return "fork"


def die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process exit when ``parent_pid``, its parent, is gone.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` has the kernel kill the worker the moment
    its parent exits, however the parent died (``kill -9`` included). If the parent is
    already gone when this runs, the worker exits at once. Elsewhere a no-op (the pool's own
    shutdown still ends workers of a parent that exits normally).
    """
    if sys.platform.startswith("linux"):
        pr_set_pdeathsig = 1  # <linux/prctl.h>
        try:
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # orphaned before prctl took effect
        os._exit(1)


# Worker state. It must be module-global: a pool worker receives only the picklable
# arguments of each task, so the generator (with its loaded sources), the plan and the
# splits are sent once through the pool's initializer and kept here for the life of the
# worker process, instead of being pickled again for every image. _init_worker sets it;
# _generate_one reads it. (The Ray backend, synth/ray_backend.py, uses the same pair.)
_WORKER: dict[str, Any] = {}


def _init_worker(generator: Generator, out: Path, seed: int, plan: Sequence[dict],
                 splits: Sequence[str]) -> None:
    keep_freed_memory()  # spawned workers start with the default allocator settings
    _WORKER.clear()
    _WORKER.update(generator=generator, out=Path(out), seed=seed, plan=plan, splits=splits)
    setup = getattr(generator, "setup", None)
    if callable(setup):
        setup()


def _init_pool_worker(parent_pid: int, *args: Any) -> None:
    die_with_parent(parent_pid)
    _init_worker(*args)


def _out_gone(out: Path) -> UserError:
    return UserError(f"--out {out}: removed or emptied while the run was writing it "
                     f"({RUN_STATE} is gone); start again")


def _generate_one(index: int) -> tuple[int, int, list[str]]:
    w = _WORKER
    out = w["out"]
    if not os.path.exists(out / RUN_STATE):  # one stat per image; the run state lives until the end
        raise _out_gone(out)
    sample = w["generator"].generate(index, image_rng(w["seed"], index), w["plan"][index])
    # Writes never (re)create `out` or its .parts/: an image in flight when the folder was
    # removed fails here instead of bringing the folder back.
    try:
        part = write_sample(out, index, w["splits"][index], sample, make_root=False)
        atomic_write_json(out / PARTS / f"{image_stem(index)}.json", part, compact=True,
                          within=out / PARTS)
    except UserError:
        if not os.path.exists(out / RUN_STATE):
            raise _out_gone(out) from None
        raise
    flags = [f"{image_stem(index)}: {f}" for f in sample.fields.get("flags", [])]
    return index, len(part["annotations"]), flags


def _parts(out: Path, indices: Sequence[int]):
    for index in indices:
        path = out / PARTS / f"{image_stem(index)}.json"
        try:
            yield json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise UserError(f"{path}: missing (was --out {out} changed while the run wrote "
                            "it?); resume with --resume to make the image again") from None
        except (OSError, ValueError) as err:
            raise UserError(f"{path}: unreadable part file ({err}); delete it and resume with "
                            "--resume") from None


def run(generator: Generator, options: RunOptions,
        on_progress: Callable[[int, int], None] | None = None) -> RunSummary:
    """Generate a dataset (or one shard of it) into ``options.out``; see the module doc."""
    if not 1 <= options.num <= MAX_IMAGES:
        raise UserError(f"--num {options.num}: need 1 to {MAX_IMAGES} images")
    if options.seed < 0:
        raise UserError(f"--seed {options.seed}: need a seed >= 0")
    if not 1 <= options.workers <= MAX_WORKERS:
        raise UserError(f"--workers {options.workers}: need 1 to {MAX_WORKERS}")
    if options.shard is not None and options.shard[1] > options.num:
        raise UserError(f"--shard {options.shard[0]}/{options.shard[1]}: more shards than the "
                        f"{options.num} images of --num")
    ratios = list(options.split_ratios)
    if (len(ratios) != len(SPLITS) or not all(math.isfinite(r) and r >= 0 for r in ratios)
            or sum(ratios) <= 0):
        raise UserError(f"splits {ratios}: need {len(SPLITS)} finite train:val:test ratios "
                        ">= 0 with a positive sum, e.g. [8, 1, 1]")
    if options.backend not in ("local", "ray"):
        raise UserError(f"--backend {options.backend!r}: expected local or ray")
    if options.address is not None and options.backend != "ray":
        raise UserError(f"--address {options.address}: only with --backend ray")
    if options.backend == "ray":  # a missing Ray fails in one line, before --out is touched

        check_ray(options.address)
    out = Path(options.out)
    config = to_dict(generator.config)
    shard_text = f"{options.shard[0]}/{options.shard[1]}" if options.shard else None
    state = {"generator": generator.name, "config": config, "seed": options.seed,
             "num": options.num, "shard": shard_text,
             "split_ratios": list(options.split_ratios), "created": utc_now()}
    # The plan may refuse the settings (e.g. --num vs a per-class count): ask before --out.
    plan = generator.plan(options.num, options.seed)
    labels = assign_splits(options.num, list(options.split_ratios), options.seed)
    splits = [SPLITS[k] for k in labels]
    indices = list(shard_indices(options.num, options.shard))
    claim_options = {"owned": DATASET_OUTPUTS, "resume": options.resume,
                     "overwrite": options.overwrite, "legacy": dataset_legacy(out)}
    # Every check before anything is touched: the folder rule, then a resume's own state.
    check_dir(out, DATASET_KIND, **claim_options)
    done, created = (resume_state(out, state, indices) if options.resume
                     else (set(), state["created"]))
    claim = claim_dir(out, DATASET_KIND, **claim_options)
    try:
        summary = _generate(generator, options, out, claim_state=claim.state, plan=plan,
                            splits=splits, indices=indices, done=done, created=created,
                            state=state, on_progress=on_progress)
    finally:
        claim.release()
    return summary


def _generate(generator: Generator, options: RunOptions, out: Path, *, claim_state: str,
              plan: Sequence[dict], splits: Sequence[str], indices: Sequence[int],
              done: set[int], created: str, state: dict,
              on_progress: Callable[[int, int], None] | None) -> RunSummary:
    """The run proper, in a claimed ``out``: images, then COCO files, card, validation."""
    config, shard_text = state["config"], state["shard"]
    if claim_state != "resumed":
        atomic_write_json(out / RUN_STATE, state)
    else:
        remove_interrupted_writes(out)
    (out / PARTS).mkdir(exist_ok=True)
    start = time.perf_counter()
    todo = [i for i in indices if i not in done]
    flagged: list[str] = []
    progress = ProgressBar("generating", len(indices), enabled=options.progress,
                           completed=len(indices) - len(todo))
    with progress as bar:
        if options.backend == "ray" and todo:

            with closing(generate_on_ray(generator, out, options.seed, plan, splits, todo,
                                         address=options.address,
                                         num_cpus=options.workers)) as results:
                _consume(results, bar, flagged, on_progress)
        elif options.workers == 1 or len(todo) <= 1:
            _init_worker(generator, out, options.seed, plan, splits)
            results = map(_generate_one, todo)
            _consume(results, bar, flagged, on_progress)
        else:
            context = multiprocessing.get_context(_start_method())
            with ProcessPoolExecutor(options.workers, mp_context=context,
                                     initializer=_init_pool_worker,
                                     initargs=(os.getpid(), generator, out, options.seed,
                                               plan, splits)) as pool:
                chunk = 2  # small chunks, so that both workers finish at nearly the same time
                try:
                    _consume(pool.map(_generate_one, todo, chunksize=chunk), bar, flagged,
                             on_progress)
                except BaseException:  # an image failed or Ctrl-C: start no further image
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise
    # Flags of images done before an interruption are read back from their parts.
    flagged = sorted(set(flagged) | _flags_of(out, [i for i in indices if i in done]))
    counts = {s: sum(1 for i in indices if splits[i] == s) for s in SPLITS}
    extra = {"shard": shard_text, "num_total": options.num} if shard_text else {}
    extra.update(generator.manifest_fields())
    manifest = make_manifest(generator.name, config, options.seed, generator.categories(),
                             counts, created=created, split_ratios=list(options.split_ratios),
                             **extra)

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
