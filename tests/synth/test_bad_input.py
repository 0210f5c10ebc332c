"""Bad input and data-loss cases of the synth commands: exit code 2, one `error:` line, and the
folder tree exactly as it was (every path and every file's bytes)."""

import errno
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.errors import UserError
from clutterkit.synth.plants import build_generator
from clutterkit.synth.runner import RunOptions, run

SETS = ["size=[96,96]", "instances=[3,4]"]
CLI_SETS = [item for s in SETS for item in ("--set", s)] + ["--quiet"]
runner = CliRunner()


def tree(root: Path) -> dict[str, str]:
    """Every path under ``root`` with what it is: a file's sha256, "dir", or a link's target."""
    def what(p: Path) -> str:
        if p.is_symlink():
            return f"-> {os.readlink(p)}"
        return "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()

    return {str(p.relative_to(root)): what(p) for p in sorted(Path(root).rglob("*"))}


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def refused(result, *words: str) -> str:
    """Assert exit code 2 and exactly one output line, ``error: …`` holding ``words``."""
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """Two finished plant datasets (shards of one run) made once for this module."""
    root = tmp_path_factory.mktemp("made")
    for k in (1, 2):
        run(build_generator(None, SETS), RunOptions(out=root / f"s{k}", num=4, seed=0,
                                                    shard=(k, 2), progress=False))
    return root


@pytest.fixture
def work(made, tmp_path):
    """A fresh copy of the made datasets: ``work/s1``, ``work/s2``."""
    for name in ("s1", "s2"):
        shutil.copytree(made / name, tmp_path / name)
    return tmp_path


# ----------------------------------------------------------------------------- data loss


def test_merge_into_an_input_deletes_nothing(work):
    before = tree(work)
    refused(invoke("synth", "merge", work / "s1", work / "s2", "--out", work / "s1",
                   "--overwrite"), "is or holds the input")
    refused(invoke("synth", "merge", work / "s1", work / "s2", "--out", work, "--overwrite"),
            "is or holds the input")
    assert tree(work) == before


def test_merge_of_a_missing_input_leaves_no_output(work):
    before = tree(work)
    refused(invoke("synth", "merge", work / "s1", work / "nope", "--out", work / "m"), "nope")
    assert tree(work) == before


def test_merge_refused_half_way_leaves_no_half_dataset(work):
    manifest = work / "s2" / "dataset.json"
    manifest.write_text(manifest.read_text().replace('"generator": "plants"',
                                                     '"generator": "ycb"'))
    before = tree(work)
    refused(invoke("synth", "merge", work / "s1", work / "s2", "--out", work / "m"),
            "generator or categories differ")
    assert tree(work) == before


def test_merge_of_an_input_missing_an_image_file_names_it_and_writes_nothing(work):
    (work / "s1" / "images" / "000001.png").unlink()
    before = tree(work)
    refused(invoke("synth", "merge", work / "s1", work / "s2", "--out", work / "m"),
            str(work / "s1" / "images" / "000001.png"), "missing")
    assert tree(work) == before  # checked before --out was made


def _full_disk(monkeypatch, hit) -> None:
    """Make ``os.replace`` (every atomic write's last step) fail with ENOSPC for the targets
    ``hit(name)`` picks, as a full disk would."""
    replace = os.replace

    def full(src, dst, *args, **kwargs):
        if hit(Path(dst).name):
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        return replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", full)


@pytest.mark.parametrize("stage", ["images", "annotations"])
def test_merge_onto_a_full_disk_is_one_line_and_leaves_no_half_dataset(work, monkeypatch,
                                                                       stage):
    def hit(name):
        return name.endswith(".png") if stage == "images" else name.startswith("instances_")

    _full_disk(monkeypatch, hit)
    before = tree(work)
    line = refused(invoke("synth", "merge", work / "s1", work / "s2", "--out", work / "m"),
                   "no space left on the device")
    assert str(work / "m" / ("images" if stage == "images" else "annotations")) in line
    assert tree(work) == before


def test_a_full_disk_is_the_same_line_for_synth_and_merge(work, monkeypatch):
    monkeypatch.setattr(shutil, "copyfileobj", lambda *a, **k: (_ for _ in ()).throw(
        OSError(errno.ENOSPC, "No space left on device")))
    merged = refused(invoke("synth", "merge", work / "s1", work / "s2", "--out", work / "m"))
    monkeypatch.undo()
    _full_disk(monkeypatch, lambda name: name.endswith(".png"))
    made = refused(invoke("synth", "plants", "--out", work / "d", "--num", 2, *CLI_SETS))
    assert merged == f"error: {work / 'm' / 'images' / '000000.png'}: no space left on the device"
    assert made == f"error: {work / 'd' / 'images' / '000000.png'}: no space left on the device"


def test_card_refuses_an_annotation_without_area(work):
    path = next(p for p in sorted((work / "s1" / "annotations").glob("instances_*.json"))
                if json.loads(p.read_text())["annotations"])
    data = json.loads(path.read_text())
    first = data["annotations"][0]
    del first["area"]
    path.write_text(json.dumps(data))
    before = tree(work)
    refused(invoke("card", work / "s1"), f"{path}: annotation {first['id']} has no 'area'")
    assert tree(work) == before


def user_folder(root: Path) -> Path:
    """``root/mine``: a folder of the user's, holding one file of theirs."""
    mine = root / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    return mine


def test_augment_overwrite_spares_a_user_folder_and_the_source(work):
    mine = user_folder(work)
    before = tree(work)
    refused(invoke("augment", work / "s1", "--out", mine, "--overwrite"), "not a folder "
            "clutterkit wrote")
    refused(invoke("augment", work / "s1", "--out", work / "s1", "--overwrite"), "input")
    assert tree(work) == before


def test_show_never_overwrites_a_dataset_image_or_a_users_file(work):
    image = work / "s1" / "images" / "000000.png"
    photo = work / "photo.png"
    cv2.imwrite(str(photo), np.zeros((8, 8, 3), np.uint8))
    before = tree(work)
    for flags in ([], ["--overwrite"]):
        refused(invoke("show", work / "s2", "--out", image, *flags), "inside the clutterkit")
    refused(invoke("show", work / "s1", "--out", photo), "file exists")
    refused(invoke("show", work / "s1", "--out", photo, "--overwrite"), "not a contact sheet")
    assert tree(work) == before
    # a sheet show wrote is replaced with --overwrite, and only with it
    sheet = work / "sheet.png"
    assert invoke("show", work / "s1", "--num", 1, "--out", sheet).exit_code == 0
    refused(invoke("show", work / "s1", "--num", 2, "--out", sheet), "file exists")
    result = invoke("show", work / "s1", "--num", 2, "--out", sheet, "--overwrite")
    assert result.exit_code == 0, result.output


def test_fuse_into_a_dataset_leaves_it_alone(work, tmp_path):
    rgb, depth = tmp_path / "rgb", tmp_path / "depth"
    rgb.mkdir(), depth.mkdir()
    cv2.imwrite(str(rgb / "a.png"), np.full((6, 8, 3), 90, np.uint8))
    cv2.imwrite(str(depth / "a.png"), np.full((6, 8), 500, np.uint16))
    before = tree(work)
    for flags in ([], ["--overwrite"]):
        refused(invoke("fuse", "--rgb", rgb, "--depth", depth, "--out", work / "s1", *flags),
                str(work / "s1"))
    refused(invoke("fuse", "--rgb", rgb, "--depth", depth, "--out", rgb), "input")
    refused(invoke("fuse", "--rgb", rgb, "--depth", depth, "--out", work / "f", "--alpha",
                   "nan"), "--alpha")
    assert tree(work) == before


def test_synth_overwrite_keeps_a_users_file_in_a_dataset_folder(work):
    (work / "s1" / "notes.txt").write_text("mine")
    before = tree(work)
    refused(invoke("synth", "plants", "--out", work / "s1", "--num", 4, "--overwrite",
                   *CLI_SETS), "notes.txt", "did not write there")
    assert tree(work) == before


# ----------------------------------------------------------------------------- bad values


@pytest.mark.parametrize("flags, words", [
    (["--seed", "-1"], ["--seed", "greater than or equal to 0"]),
    (["--num", "1e12"], ["--num", "integer"]),
    (["--num", "1000000000000"], ["--num", "less than or equal to 1000000"]),
    (["--workers", "0"], ["--workers", "greater than or equal to 1"]),
    (["--shard", "3/2"], ["1 <= k <= N"]),
    (["--num", "2", "--shard", "3/3"], ["more shards"]),
    (["--set", "splits=[0,0,0]"], ["splits"]),
    (["--set", "splits=[8,1,.nan]"], ["splits"]),
    (["--bogus"], ["No such option"]),
    (["--resume", "--overwrite"], ["exclude each other"]),
    (["--set", "size=[60000,60000]"], ["size[0]", "above its maximum 8192"]),
    (["--set", "scale=[-1,-0.5]"], ["config key 'scale[0]': -1.0 must be above 0.0"]),
    (["--set", "scale=[0,1]"], ["config key 'scale[0]': 0.0 must be above 0.0"]),
    (["--set", "scale=[1,50]"], ["config key 'scale[1]': 50.0 is above its maximum 10.0"]),
    (["--set", "source_scale=0"], ["config key 'source_scale': 0.0 must be above 0.0"]),
    (["--set", "grasp.finger_height_px=-2"], ["'grasp.finger_height_px'", "above 0.0"]),
])
def test_bad_flags_are_one_line_and_touch_nothing(tmp_path, flags, words):
    out = tmp_path / "d"
    refused(invoke("synth", "plants", "--out", out, *CLI_SETS, *flags), *words)
    assert list(tmp_path.iterdir()) == []


def test_huge_camera_is_one_line(tmp_path):
    refused(invoke("synth", "ycb", "--out", tmp_path / "d", "--set", "camera.width=60000"),
            "camera.width", "above its maximum 8192")
    assert list(tmp_path.iterdir()) == []


def test_usage_errors_are_one_line_without_a_panel(tmp_path):
    refused(invoke("validate"), "Missing argument")
    refused(invoke("show", tmp_path, "--out", tmp_path / "x.png", "--num", 0), "--num")
    refused(invoke("no-such-command"), "No such command")


def test_counts_past_their_range_touch_nothing(work):
    before = tree(work)
    refused(invoke("show", work / "s1", "--num", 401, "--out", work / "sheet.png"), "400")
    refused(invoke("augment", work / "s1", "--out", work / "a", "--copies", 10**6),
            "--copies", "exceed")
    assert tree(work) == before


def test_resume_refuses_what_it_cannot_continue(work):
    mine = user_folder(work)
    before = tree(work)
    refused(invoke("synth", "plants", "--out", mine, "--resume", *CLI_SETS), "not a folder "
            "clutterkit wrote")
    refused(invoke("synth", "plants", "--out", work / "s1", "--resume", "--num", 4, *CLI_SETS),
            "finished dataset")
    assert tree(work) == before


class Interrupted:
    """The plant generator, stopped (as by Ctrl-C) when it reaches image ``stop``."""

    def __init__(self, stop: int):
        self.inner, self.stop = build_generator(None, SETS), stop
        self.name, self.config = self.inner.name, self.inner.config
        self.categories, self.plan = self.inner.categories, self.inner.plan
        self.manifest_fields = self.inner.manifest_fields

    def generate(self, index, rng, plan):
        if index == self.stop:
            raise KeyboardInterrupt
        return self.inner.generate(index, rng, plan)


def test_coco_polygon_of_strings_is_one_line_naming_file_and_field(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), np.full((64, 64, 3), 120, np.uint8))
    source = tmp_path / "strings.json"
    for polygon, shown in (([1, 2, 40, 2, 40, 40, "2", 40], "coordinate 6 is '2'"),
                           (["a", "b", "c", "d", "e", "f"], "coordinate 0 is 'a'")):
        source.write_text(json.dumps({
            "images": [{"id": 1, "file_name": "a.png", "height": 64, "width": 64}],
            "categories": [{"id": 1, "name": "Singularized Cutting"}],
            "annotations": [{"id": 5, "image_id": 1, "category_id": 1, "iscrowd": 0,
                             "segmentation": [polygon]}]}))
        refused(invoke("synth", "plants", "--source", f"coco:{source}", "--out",
                       tmp_path / "d", *CLI_SETS),
                f"{source}: annotations[0]: field 'segmentation' polygon 0 {shown}, not a "
                "finite number")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "strings.json"]


class RemovesOut(Interrupted):
    """The plant generator that deletes the dataset folder while it makes image ``stop``
    (as a user's ``rm -r`` does while the image is in flight), then finishes the image."""

    def __init__(self, stop: int, out: Path):
        super().__init__(stop)
        self.out = out

    def generate(self, index, rng, plan):
        for _ in range(50 if index == self.stop else 0):  # another worker may write meanwhile
            shutil.rmtree(self.out, ignore_errors=True)
            if not self.out.exists():
                break
        return self.inner.generate(index, rng, plan)


@pytest.mark.parametrize("workers", [1, 2])
def test_out_removed_mid_image_is_not_recreated(tmp_path, workers):
    out = tmp_path / "d"
    with pytest.raises(UserError, match="removed or emptied while the run was writing it"):
        run(RemovesOut(1, out), RunOptions(out=out, num=6, seed=0, workers=workers,
                                           progress=False))
    assert not out.exists()  # neither the image in flight nor another worker made it again


def test_a_stray_file_in_parts_is_one_line_and_kept(tmp_path):
    out = tmp_path / "d"
    with pytest.raises(KeyboardInterrupt):
        run(Interrupted(2), RunOptions(out=out, num=5, seed=0, progress=False))
    (out / ".parts" / "notes.json").write_text("{}")
    before = tree(tmp_path)
    refused(invoke("synth", "plants", "--out", out, "--num", 5, "--resume", *CLI_SETS),
            "notes.json", "not a part file")
    assert tree(tmp_path) == before
    (out / ".parts" / "notes.json").unlink()
    (out / ".parts" / "000999.json").write_text("{}")
    refused(invoke("synth", "plants", "--out", out, "--num", 5, "--resume", *CLI_SETS),
            "000999.json", "not one of this run's")
    (out / ".parts" / "000999.json").unlink()
    result = invoke("synth", "plants", "--out", out, "--num", 5, "--resume", *CLI_SETS)
    assert result.exit_code == 0, result.output


# ----------------------------------------------------------------------------- processes

CHILD_RUN = textwrap.dedent("""
    import sys
    from pathlib import Path
    from clutterkit.synth.plants import build_generator
    from clutterkit.synth.runner import RunOptions, run
    run(build_generator(None, {sets!r}), RunOptions(out=Path(sys.argv[1]), num=2000, seed=0,
        workers=int(sys.argv[2]), progress=False))
""").format(sets=SETS)


def start_run(out: Path, workers: int) -> subprocess.Popen:
    """A generation of 2000 images into ``out`` in another process; returns once it writes."""
    proc = subprocess.Popen([sys.executable, "-c", CHILD_RUN, str(out), str(workers)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not any((out / ".parts").glob("*.json")):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "the child run never started writing"
        time.sleep(0.1)
    return proc


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)
    proc.stderr.close()


def test_a_second_run_into_a_busy_out_fails_in_one_line(tmp_path):
    out = tmp_path / "d"
    first = start_run(out, workers=1)
    try:
        for flags in (["--resume"], ["--overwrite"]):
            refused(invoke("synth", "plants", "--out", out, "--num", 2000, *flags, *CLI_SETS),
                    "another clutterkit process is writing there")
        assert first.poll() is None  # the first run goes on undisturbed
    finally:
        stop(first)


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting for its reaper does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux")
def test_pool_workers_die_with_a_killed_runner(tmp_path):
    main = start_run(tmp_path / "d", workers=2)
    workers: list[int] = []
    try:
        children = Path(f"/proc/{main.pid}/task/{main.pid}/children").read_text().split()
        workers = [int(pid) for pid in children]
        assert len(workers) == 2
        os.kill(main.pid, signal.SIGKILL)
        main.wait(timeout=30)
        deadline = time.monotonic() + 10
        while any(alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(alive(pid) for pid in workers)
    finally:
        stop(main)
        for pid in filter(alive, workers):  # when the test fails: leave no orphan behind
            os.kill(pid, signal.SIGKILL)


def test_out_removed_while_running_is_one_line(tmp_path):
    out = tmp_path / "d"
    cli = [sys.executable, "-m", "clutterkit.cli", "synth", "plants", "--out", str(out),
           "--num", "2000", "--workers", "1", *CLI_SETS]
    proc = subprocess.Popen(cli, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while not any((out / ".parts").glob("*.json")):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        shutil.rmtree(out, ignore_errors=True)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    lines = [ln for ln in err.decode().splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1, err.decode()
    assert lines[0].startswith("error: ") and str(out) in lines[0]


NOISY = textwrap.dedent("""
    import sys
    from clutterkit.cli import main
    for args in {commands!r}:
        sys.argv = ["clutterkit", *args]
        try:
            main()
        except SystemExit as stop:
            print("exit", stop.code)
""")


def test_no_library_noise_before_the_error_line(tmp_path):
    """pybullet's build-time banner, OpenCV's [ WARN] and libpng's own error line are C-level
    output: only a real process shows them, so the commands run in one."""
    ok, png = cv2.imencode(".png", np.zeros((20, 20, 3), np.uint8))
    broken = bytearray(png.tobytes())
    broken[60] ^= 0xFF  # a damaged IDAT: libpng reports "incorrect data check"
    fuse = []
    for name in ("damaged", "dangling"):
        rgb, depth = tmp_path / f"rgb_{name}", tmp_path / f"depth_{name}"
        rgb.mkdir(), depth.mkdir()
        cv2.imwrite(str(depth / "a.png"), np.zeros((20, 20), np.uint16))
        fuse.append(["fuse", "--rgb", str(rgb), "--depth", str(depth), "--quiet", "--out",
                     str(tmp_path / f"out_{name}")])
    (tmp_path / "rgb_damaged" / "a.png").write_bytes(bytes(broken))
    (tmp_path / "rgb_dangling" / "a.png").symlink_to(tmp_path / "gone.png")  # OpenCV warns
    commands = [["synth", "ycb", "--out", str(tmp_path / "y"), "--set", "scenes=bogus"],
                *fuse, ["validate", str(tmp_path / "missing")]]
    before = tree(tmp_path)
    done = subprocess.run([sys.executable, "-c", NOISY.format(commands=commands)],
                          capture_output=True, text=True, timeout=300)
    assert done.stdout.split() == ["exit", "2"] * len(commands), done.stdout
    lines = done.stderr.splitlines()
    assert len(lines) == len(commands) and all(ln.startswith("error: ") for ln in lines), \
        done.stderr
    assert "scenes" in lines[0] and "a.png: not a readable image" in lines[1] + lines[2]
    assert tree(tmp_path) == before
