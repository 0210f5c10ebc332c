"""The GPU bundle (benchmarks/gpu_bundle.py): what it carries, and that training, predict and
evaluate import in a venv holding only the GPU machine's packages plus the bundle's.

The whole CPU dry run (``make gpu-dry-run``: the bundle's datasets and wheels, every paper
preset, FPS and DDP; about 5 minutes) is a step of ``.ci/run`` after ``make test``."""

from __future__ import annotations

import importlib.util
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def gpu_bundle():
    spec = importlib.util.spec_from_file_location("gpu_bundle",
                                                  REPO / "benchmarks" / "gpu_bundle.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_bundle_carries_what_training_needs_and_the_machine_lacks(gpu_bundle):
    machine = gpu_bundle.machine_distributions()
    assert {"torch", "torchvision", "opencv-python-headless", "typer"} <= machine
    carried = gpu_bundle.carried_distributions()
    assert {"pycocotools", "albumentations", "pydantic"} <= set(carried)
    assert not set(carried) & gpu_bundle.SYNTH_ONLY
    assert not (set(carried) & machine) - set(gpu_bundle.ALWAYS_CARRY)
    assert all(version[0].isdigit() for version in carried.values())


def test_training_predict_and_evaluate_import_without_the_generators(gpu_bundle, tmp_path):
    carried = gpu_bundle.carried_distributions()
    python = gpu_bundle.machine_venv(tmp_path / "venv", also=set(carried))
    site = gpu_bundle.link_project(tmp_path / "site")
    modules = ["clutterkit.cli", "clutterkit.train.engine", "clutterkit.train.predict",
               "clutterkit.train.data", "clutterkit.train.grasp_data",
               "clutterkit.train.models.maskrcnn", "clutterkit.train.models.yolact",
               "clutterkit.train.models.adaptis", "clutterkit.train.models.grconvnet",
               "clutterkit.train.grconv", "clutterkit.grasp.rects", "clutterkit.synth.augment",
               "clutterkit.evaluate.cli", "clutterkit.evaluate.report"]
    script = ("import importlib, importlib.util, sys\n"
              f"for name in {modules!r}: importlib.import_module(name)\n"
              "absent = [m for m in ('pyrender', 'pybullet', 'trimesh')\n"
              "          if importlib.util.find_spec(m) is None]\n"
              "print(' '.join(absent), '|', sorted(m for m in sys.modules if m in\n"
              "      ('pyrender', 'pybullet', 'trimesh', 'OpenGL')))\n")
    done = subprocess.run([str(python), "-c", script], cwd=tmp_path, capture_output=True,
                          text=True, env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split() == ["pyrender", "pybullet", "trimesh", "|", "[]"]


def test_the_venv_lacks_what_the_machine_lacks(gpu_bundle, tmp_path):
    python = gpu_bundle.machine_venv(tmp_path / "venv")
    probe = ("import importlib.util as u; print([m for m in ('torch', 'cv2', 'pycocotools', "
             "'albumentations', 'pybullet') if u.find_spec(m)])")
    done = subprocess.run([str(python), "-c", probe], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == "['torch', 'cv2']"


def test_an_oversized_bundle_fails_in_one_line(gpu_bundle, monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(gpu_bundle, "build", lambda out, counts, fresh: {
        "sizes_mib": {"data/cucumbers": 70.0}, "bundle_mib": 70.0, "working_tree_mib": 2.0})
    with pytest.raises(SystemExit) as stop:
        gpu_bundle.main(["build", "--out", str(tmp_path)])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "72.0 MiB, over 60 MiB" in err


def test_dry_run_without_a_bundle_says_so(gpu_bundle, tmp_path):
    with pytest.raises(SystemExit, match="holds no bundle"):
        gpu_bundle.dry_run(tmp_path / "none", tmp_path / "work", 2)
    assert not (tmp_path / "work").exists()


def test_folders_it_did_not_write_are_refused_and_kept(gpu_bundle, tmp_path, capsys):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    (foreign / "wheels").mkdir()
    (foreign / "wheels" / "other-1.0-py3-none-any.whl").write_text("")
    with pytest.raises(SystemExit) as stop:
        gpu_bundle.main(["build", "--out", str(foreign)])
    assert stop.value.code == 2 and "not empty" in capsys.readouterr().err
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    (bundle / "bundle.json").write_text("{}")
    with pytest.raises(SystemExit) as stop:
        gpu_bundle.main(["dry-run", "--bundle", str(bundle), "--work", str(foreign)])
    assert stop.value.code == 2 and "--work" in capsys.readouterr().err
    assert (foreign / "notes.txt").read_text() == "keep me"
    assert (foreign / "wheels" / "other-1.0-py3-none-any.whl").exists()
