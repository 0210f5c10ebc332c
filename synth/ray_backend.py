"""Generation on a Ray cluster: ``clutterkit synth … --backend ray [--address …]``.

The runner (:mod:`clutterkit.synth.runner`) stays in charge of everything that makes a
dataset a dataset — the plan, the splits, ``--out``'s claim and resume, the COCO files, the
card and validation — and hands this module only the image indices still to do. Here they are
cut into chunks and scheduled as Ray tasks; each task runs the local runner's own worker code
(``_init_worker`` once per worker process and run, then ``_generate_one`` per image), so an
image is written by the same ``write_sample`` + part-file protocol as on one machine. Hence:

- **same bytes**: image ``i`` still comes from ``default_rng([seed, i])`` alone and the
  driver streams the parts into the COCO files in index order, whatever node made them;
- **resume**: a part file marks an image done, so ``--resume`` after a killed driver (or a
  killed local run) regenerates only the images without one;
- **lost workers**: a chunk whose worker or node died is run again by Ray (``max_retries``);
  rewriting an image is harmless, every write is atomic and deterministic. Errors raised by
  the generator itself are not retried: they surface as they would locally.

The driver keeps a bounded window of chunks in flight, so its memory does not grow with
``--num``. ``--out`` (and any input folder the generator reads) must be a path every node
sees, e.g. a shared file system mounted at the same place; the driver resolves it to an
absolute path. Ray is an optional extra: ``pip install 'clutterkit[ray]'``.
"""

from __future__ import annotations

import contextlib
import logging
import math
import socket
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from clutterkit.errors import UserError

INSTALL_HINT = "pip install 'clutterkit[ray]' (or: pip install 'ray[client]>=2.9')"
MAX_RETRIES = 3  # Ray reruns a chunk this many times when its worker process or node dies
MAX_CHUNK = 8  # images per task at most: scheduling cost is a few ms per task
CHUNKS_PER_CPU = 4  # guided chunking: a chunk is about remaining / (CHUNKS_PER_CPU · CPUs)
WINDOW_PER_CPU = 2  # chunks in flight per cluster CPU (keeps every CPU fed, bounds memory)
CONNECT_TIMEOUT_S = 5.0  # how long check_ray waits for a HOST:PORT to accept a connection

# Per worker process: the run whose generator is set up here (see _generate_chunk).
_WORKER_RUN: dict[str, str] = {}


def import_ray() -> Any:
    """The ``ray`` module, or a one-line :class:`UserError` saying how to install it."""
    try:
        import ray  # start-up: defers ray
    except ImportError:
        raise UserError(f"--backend ray: Ray is not installed; {INSTALL_HINT}") from None
    return ray


def check_ray(address: str | None) -> None:
    """Fail fast, in one line, before a run touches ``--out``: Ray missing, a malformed
    ``address``, or a ``HOST:PORT`` / ``ray://HOST:PORT`` where nothing listens (Ray itself
    would retry for minutes). ``None`` and ``"auto"`` are checked when connecting."""
    import_ray()
    if address is None or address == "auto":
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise UserError(f"--address {address}: expected auto, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as err:
        raise UserError(f"--address {address}: no Ray cluster answers there ({err.strerror or err}); "
                        "start one with `ray start --head` or check the address") from None


@contextlib.contextmanager
def connected(address: str | None, num_cpus: int) -> Iterator[Any]:
    """Connect to Ray for the duration of a run; yields the ``ray`` module.

    ``address`` None starts a private local Ray with ``num_cpus`` CPUs (shut down at the
    end); ``"auto"`` joins the cluster this machine belongs to (``ray start``);
    ``"ray://HOST:PORT"`` goes through the Ray Client; ``"HOST:PORT"`` joins a cluster's GCS.
    A process that already called ``ray.init`` (a notebook, a test, ``ray job submit``) is
    reused as it is and left connected.
    """
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    try:
        if address is None:
            ray.init(num_cpus=num_cpus, include_dashboard=False, logging_level=logging.WARNING)
        else:
            ray.init(address=address, logging_level=logging.WARNING)
    except (ConnectionError, ValueError, RuntimeError) as err:
        where = address or "a local Ray"
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise UserError(f"--address {where}: cannot connect to Ray ({first}); start a cluster "
                        "with `ray start --head` or check the address") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def chunk_size(remaining: int, cpus: int) -> int:
    """Images in the next task: large while much is left, down to 1 near the end (guided).

    ``remaining`` images not yet submitted, ``cpus`` the cluster's CPU count; between 1 and
    :data:`MAX_CHUNK`, so the last tasks are small and every CPU finishes at nearly once.
    """
    return max(1, min(MAX_CHUNK, math.ceil(remaining / (CHUNKS_PER_CPU * max(1, cpus)))))


def _generate_chunk(run_id: str, shared: list, indices: list[int]) -> list[tuple[int, int, list]]:
    """Ray task: make images ``indices`` of run ``run_id`` into ``--out``; returns
    ``(index, n_instances, flags)`` per image, as the local runner's pool does.

    ``shared`` holds one object ref (wrapped in a list, so Ray does not fetch it for every
    task) to ``(generator, out, seed, plan, splits)``; a worker fetches it and sets the
    generator up once per run.
    """
    # start-up: defers numpy, cv2, pycocotools
    from clutterkit.synth.runner import _generate_one, _init_worker

    if _WORKER_RUN.get("run") != run_id:
        import ray  # start-up: defers ray

        generator, out, seed, plan, splits = ray.get(shared[0])
        _init_worker(generator, out, seed, plan, splits)
        _WORKER_RUN["run"] = run_id
    return [_generate_one(index) for index in indices]


def generate_on_ray(generator: Any, out: Path, seed: int, plan: Sequence[dict],
                    splits: Sequence[str], todo: Sequence[int], *, address: str | None,
                    num_cpus: int) -> Iterator[tuple[int, int, list[str]]]:
    """Make images ``todo`` as Ray tasks; yields ``(index, n_instances, flags)`` as each
    chunk finishes (in completion order, not index order).

    ``generator``, ``seed``, ``plan`` (one dict per index) and ``splits`` (one split name per
    index) are those of :func:`clutterkit.synth.runner.run`; ``out`` must be a folder every
    node sees. ``address`` and ``num_cpus`` as in :func:`connected`. Chunks still in flight
    when the caller stops early (an error, Ctrl-C) are cancelled.
    """
    with connected(address, num_cpus) as ray:
        from ray.exceptions import RayError, RayTaskError  # start-up: defers ray

        from clutterkit.dataset import image_stem  # start-up: defers numpy, cv2, pycocotools

        task = ray.remote(max_retries=MAX_RETRIES, retry_exceptions=False)(_generate_chunk)
        cpus = int(ray.cluster_resources().get("CPU", 1))
        shared = [ray.put((generator, Path(out).resolve(), seed, list(plan), list(splits)))]
        run_id = uuid.uuid4().hex
        queue = list(todo)
        position = 0
        in_flight: list = []
        chunk_of: dict = {}  # object ref -> the indices of its chunk (for error messages)
        try:
            while position < len(queue) or in_flight:
                while position < len(queue) and len(in_flight) < WINDOW_PER_CPU * cpus:
                    size = chunk_size(len(queue) - position, cpus)
                    chunk = queue[position:position + size]
                    ref = task.remote(run_id, shared, chunk)
                    in_flight.append(ref)
                    chunk_of[ref] = chunk
                    position += size
                ready, in_flight = ray.wait(in_flight, num_returns=1)
                chunk = chunk_of.pop(ready[0])
                try:
                    results = ray.get(ready[0])
                except RayTaskError as err:  # the generator raised: as it would locally
                    cause = getattr(err, "cause", None)
                    if isinstance(cause, UserError):
                        raise UserError(str(cause)) from None
                    raise
                except RayError as err:  # workers or nodes lost more often than Ray retries
                    span = f"{image_stem(chunk[0])}-{image_stem(chunk[-1])}"
                    raise UserError(f"--backend ray: images {span} failed {MAX_RETRIES + 1} "
                                    f"times ({type(err).__name__}); the images already made "
                                    "are kept: rerun with --resume") from None
                yield from results
        finally:
            if in_flight:  # stopped early: let no task write into --out after we return
                for ref in in_flight:
                    with contextlib.suppress(Exception):
                        ray.cancel(ref)
                with contextlib.suppress(Exception):
                    ray.wait(in_flight, num_returns=len(in_flight), timeout=30)
