"""--backend ray: the same bytes as the local runner, resume after a killed driver, one-line
errors. One local Ray (2 CPUs, no dashboard) serves the whole module."""

import importlib.util
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time

import pytest
from typer.testing import CliRunner

from clutterkit.errors import UserError
from clutterkit.synth.cli import synth_app
from clutterkit.synth.plants import build_generator as build_plants
from clutterkit.synth.runner import RunOptions, run

from .conftest import tree_digest

HAS_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(not HAS_RAY, reason="ray is not installed (pip install "
                               "'clutterkit[ray]')")
PLANT_SETS = ["size=[96,96]", "instances=[3,5]"]
CUCUMBER_SETS = ["camera.width=96", "camera.height=72", "pile.min=2", "pile.max=4",
                 "physics.max_settle_steps=600"]


@pytest.fixture(scope="module")
def local_ray():
    """A private 2-CPU Ray for this module, in its own temp dir; yields the GCS address."""
    import ray

    temp_dir = tempfile.mkdtemp(prefix="ray_", dir="/tmp")  # short: Ray's socket paths
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")  # workers inherit it (cucumber renders)
    ray.init(num_cpus=2, include_dashboard=False, _temp_dir=temp_dir,
             logging_level=logging.WARNING)
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()
        shutil.rmtree(temp_dir, ignore_errors=True)


def invoke(args):
    result = CliRunner().invoke(synth_app, args)
    assert result.exit_code == 0, result.output
    return result.output


@needs_ray
def test_plants_on_ray_equal_local_run(local_ray, tmp_path):
    common = ["plants", "--num", "12", "--seed", "5", "-q",
              *(arg for s in PLANT_SETS for arg in ("--set", s))]
    invoke([*common, "--out", str(tmp_path / "local"), "--workers", "2"])
    line = invoke([*common, "--out", str(tmp_path / "ray"), "--backend", "ray"])
    assert line.startswith("wrote 12 images")
    local = tree_digest(tmp_path / "local")
    assert sum(name.startswith("images/") for name in local) == 12
    assert tree_digest(tmp_path / "ray") == local


@needs_ray
def test_cucumbers_on_ray_equal_local_run(local_ray, tmp_path):
    common = ["cucumbers", "--num", "3", "--seed", "2", "-q",
              *(arg for s in CUCUMBER_SETS for arg in ("--set", s))]
    invoke([*common, "--out", str(tmp_path / "local"), "--workers", "1"])
    invoke([*common, "--out", str(tmp_path / "ray"), "--backend", "ray"])
    local = tree_digest(tmp_path / "local")
    assert any(name.startswith("fused/") for name in local)
    assert tree_digest(tmp_path / "ray") == local


# A driver that makes each image slowly, so that it can be killed mid-run.
SLOW_DRIVER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from clutterkit.synth.plants import build_generator
    from clutterkit.synth.runner import RunOptions, run

    class Slow:
        def __init__(self, inner):
            self.inner, self.name, self.config = inner, inner.name, inner.config
            self.categories, self.plan = inner.categories, inner.plan
            self.manifest_fields = inner.manifest_fields

        def generate(self, index, rng, plan):
            time.sleep(0.3)
            return self.inner.generate(index, rng, plan)

    run(Slow(build_generator(None, sys.argv[3:])),
        RunOptions(out=Path(sys.argv[1]), num=20, seed=7, progress=False, backend="ray",
                   address=sys.argv[2]))
""")


@needs_ray
def test_ray_run_with_killed_driver_resumes_to_same_bytes(local_ray, tmp_path):
    out = tmp_path / "cut"
    driver = subprocess.Popen([sys.executable, "-c", SLOW_DRIVER, str(out), local_ray,
                               *PLANT_SETS], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 40
        while len(list((out / ".parts").glob("*.json"))) < 4:
            assert driver.poll() is None, "the driver ended before it could be killed"
            assert time.monotonic() < deadline, "the Ray run made no progress"
            time.sleep(0.05)
        driver.send_signal(signal.SIGKILL)
    finally:
        driver.wait()
    done = len(list((out / ".parts").glob("*.json")))
    assert 4 <= done < 20
    options = dict(num=20, seed=7, progress=False)
    run(build_plants(None, PLANT_SETS), RunOptions(out=out, resume=True, backend="ray",
                                                   **options))
    run(build_plants(None, PLANT_SETS), RunOptions(out=tmp_path / "local", workers=2, **options))
    assert tree_digest(out) == tree_digest(tmp_path / "local")


class DiesOnce:
    """The plant generator whose worker process dies the first time it starts image 3."""

    def __init__(self, marker):
        self.inner, self.marker = build_plants(None, PLANT_SETS), marker
        self.name, self.config = self.inner.name, self.inner.config
        self.categories, self.plan = self.inner.categories, self.inner.plan
        self.manifest_fields = self.inner.manifest_fields

    def generate(self, index, rng, plan):
        if index == 3 and not self.marker.exists():
            self.marker.write_text("died once")
            os._exit(1)  # a lost worker, as when a node goes away
        return self.inner.generate(index, rng, plan)


@needs_ray
def test_chunk_of_a_lost_worker_is_rerun_by_ray(local_ray, tmp_path):
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import tests
    options = dict(num=8, seed=4, progress=False)
    run(DiesOnce(tmp_path / "died"), RunOptions(out=tmp_path / "ray", backend="ray", **options))
    assert (tmp_path / "died").exists()
    run(build_plants(None, PLANT_SETS), RunOptions(out=tmp_path / "local", **options))
    assert tree_digest(tmp_path / "ray") == tree_digest(tmp_path / "local")


def test_ray_missing_fails_in_one_line_before_touching_out(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(UserError, match=r"pip install 'clutterkit\[ray\]'"):
        run(build_plants(None, PLANT_SETS),
            RunOptions(out=tmp_path / "d", num=2, progress=False, backend="ray"))
    assert not (tmp_path / "d").exists()


def test_backend_and_address_checked(tmp_path):
    generator = build_plants(None, PLANT_SETS)
    with pytest.raises(UserError, match="expected local or ray"):
        run(generator, RunOptions(out=tmp_path / "d", num=2, backend="spark"))
    with pytest.raises(UserError, match="only with --backend ray"):
        run(generator, RunOptions(out=tmp_path / "d", num=2, address="auto"))


@needs_ray
def test_unreachable_or_malformed_address_fails_before_touching_out(tmp_path):
    import socket

    with socket.socket() as probe:  # a port that was free a moment ago: nothing listens
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    generator = build_plants(None, PLANT_SETS)
    for address, message in ((f"127.0.0.1:{port}", "no Ray cluster answers"),
                             (f"ray://127.0.0.1:{port}", "no Ray cluster answers"),
                             ("headnode", "expected auto, HOST:PORT")):
        with pytest.raises(UserError, match=message):
            run(generator, RunOptions(out=tmp_path / "d", num=2, backend="ray", address=address))
    assert not (tmp_path / "d").exists()
