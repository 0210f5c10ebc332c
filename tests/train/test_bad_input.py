"""Bad input to `train` and `predict`: exit 2, one `error:` line, and nothing on disk changed.

Each case snapshots the folders involved (every file's bytes) before the command and compares
after it: a refused command must not delete, create or rewrite anything.
"""

from __future__ import annotations

import hashlib
import shutil
import zipfile
from pathlib import Path

import pytest
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.errors import UserError
from clutterkit.train.checkpoint import load_checkpoint


def snapshot(*folders: Path) -> dict[str, str]:
    """``{path: sha256 of the bytes}`` of every file under ``folders`` (folders as ``dir``)."""
    files = {}
    for folder in folders:
        if not folder.exists():
            files[str(folder)] = "absent"
            continue
        for path in sorted(folder.rglob("*")):
            files[str(path)] = "dir" if path.is_dir() else \
                hashlib.sha256(path.read_bytes()).hexdigest()
    return files


def refused(args: list[str], *folders: Path, text: str) -> str:
    """Run ``clutterkit args``; assert exit 2, one ``error:`` line holding ``text``, and
    ``folders`` unchanged. Returns the line."""
    before = snapshot(*folders)
    result = CliRunner().invoke(app, args)
    output = result.output.strip()
    assert result.exit_code == 2, result.output
    assert output.startswith("error:") and "\n" not in output, output
    assert "Traceback" not in output
    assert text in output, output
    assert snapshot(*folders) == before
    return output


def flip_bit_in_largest_tensor(path: Path) -> None:
    """Flip one bit in the middle of the biggest tensor storage of a torch zip file."""
    with zipfile.ZipFile(path) as archive:
        info = max((i for i in archive.infolist() if "/data/" in i.filename),
                   key=lambda i: i.file_size)
    raw = bytearray(path.read_bytes())
    name_len = int.from_bytes(raw[info.header_offset + 26:info.header_offset + 28], "little")
    extra_len = int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
    start = info.header_offset + 30 + name_len + extra_len
    raw[start + info.file_size // 2] ^= 0x10
    path.write_bytes(bytes(raw))


@pytest.fixture
def run_copy(tiny_run, tmp_path) -> Path:
    """A copy of the session's tiny run, free to damage."""
    return Path(shutil.copytree(tiny_run, tmp_path / "run"))


@pytest.fixture
def predictions(tiny_run, shapes_dataset, tmp_path) -> Path:
    """A predictions folder written by `clutterkit predict`."""
    out = tmp_path / "pred"
    result = CliRunner().invoke(app, ["predict", str(tiny_run), "--data", str(shapes_dataset),
                                      "--out", str(out), "--device", "cpu", "--quiet"])
    assert result.exit_code == 0, result.output
    return out


def _predict(run: Path, out: Path, *extra: str) -> list[str]:
    return ["predict", str(run), "--out", str(out), "--device", "cpu", "--quiet", *extra]


def test_predict_unknown_split_leaves_the_old_predictions(tiny_run, shapes_dataset, predictions):
    refused(_predict(tiny_run, predictions, "--data", str(shapes_dataset), "--split", "foo",
                     "--overwrite"), predictions, text="'foo'")


def test_predict_never_writes_into_its_inputs(tiny_run, shapes_dataset):
    refused(_predict(tiny_run, shapes_dataset, "--data", str(shapes_dataset), "--overwrite"),
            shapes_dataset, tiny_run, text="input")
    refused(_predict(tiny_run, tiny_run, "--data", str(shapes_dataset), "--overwrite"),
            shapes_dataset, tiny_run, text="input")


def test_predict_overwrite_refuses_a_folder_it_did_not_write(tiny_run, shapes_dataset, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    refused(_predict(tiny_run, mine, "--data", str(shapes_dataset), "--overwrite"), mine,
            text="refusing")


def test_predict_overwrite_keeps_a_users_file_among_predictions(tiny_run, shapes_dataset,
                                                                predictions):
    (predictions / "notes.txt").write_text("keep me")
    refused(_predict(tiny_run, predictions, "--data", str(shapes_dataset), "--overwrite"),
            predictions, text="notes.txt")


def test_predict_with_a_flipped_bit_checkpoint_is_one_line(run_copy, shapes_dataset, tmp_path):
    flip_bit_in_largest_tensor(run_copy / "checkpoints" / "last.pt")
    out = tmp_path / "p"
    refused(_predict(run_copy, out, "--data", str(shapes_dataset), "--checkpoint", "last"),
            run_copy, out, text="damaged")
    with pytest.raises(UserError, match="checksum"):
        load_checkpoint(run_copy / "checkpoints" / "last.pt")


def test_predict_rejects_nan_threshold_and_missing_checkpoint(tiny_run, shapes_dataset,
                                                              tmp_path):
    out = tmp_path / "p"
    refused(_predict(tiny_run, out, "--score-threshold", "nan"), out, text="finite")
    refused(_predict(tiny_run, out, "--score-threshold", "-0.5"), out, text="≥ 0")
    refused(_predict(tiny_run, out, "--num", "-3"), out, text="--num")
    refused(_predict(tiny_run, out, "--checkpoint", str(tmp_path / "nope.pt")), out,
            text="no such file")


def _train(data: Path, out: Path, *extra: str) -> list[str]:
    return ["train", "maskrcnn", "--data", str(data), "--out", str(out), "--device", "cpu",
            "--quiet", "--workers", "0", "--set", "input_size=48", "--set", "max_steps=1",
            "--set", "model.backbone=resnet18", *extra]


def test_train_never_writes_into_the_dataset(shapes_dataset):
    refused(_train(shapes_dataset, shapes_dataset, "--overwrite"), shapes_dataset, text="input")


def test_train_misspelled_or_missing_val_split_is_an_error(shapes_dataset, tmp_path):
    out = tmp_path / "r"
    line = refused(_train(shapes_dataset, out, "--set", "val_split=vall"), out,
                   text="val_split 'vall'")
    assert "val_every=0" in line


def test_train_overwrite_refuses_a_folder_it_did_not_write(shapes_dataset, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("keep me")
    refused(_train(shapes_dataset, mine, "--overwrite"), mine, text="refusing")


def test_train_overwrite_keeps_a_users_file_in_a_run(run_copy, shapes_dataset):
    (run_copy / "notes.txt").write_text("keep me")
    refused(_train(shapes_dataset, run_copy, "--overwrite"), run_copy, text="notes.txt")


def test_resume_from_a_flipped_bit_checkpoint_is_one_line(run_copy, shapes_dataset):
    flip_bit_in_largest_tensor(run_copy / "checkpoints" / "last.pt")
    refused(["train", "maskrcnn", "--data", str(shapes_dataset), "--out", str(run_copy),
             "--resume", "--quiet", "--set", "max_steps=21"], run_copy, text="damaged")


def test_resume_keeps_the_runs_seed(run_copy, shapes_dataset):
    refused(["train", "maskrcnn", "--data", str(shapes_dataset), "--out", str(run_copy),
             "--resume", "--quiet", "--seed", "5", "--set", "max_steps=21"], run_copy,
            text="keeps its seed")


def test_resume_and_overwrite_together_are_refused(run_copy, shapes_dataset):
    refused(_train(shapes_dataset, run_copy, "--resume", "--overwrite"), run_copy,
            text="--resume and --overwrite")


def test_an_unreadable_image_in_a_data_worker_is_one_line(shapes_dataset, tmp_path):
    data = Path(shutil.copytree(shapes_dataset, tmp_path / "data"))
    for image in sorted((data / "images").glob("*.png"))[1:8]:  # train images after the first
        image.write_bytes(b"not a png")
    line = refused(_train(data, tmp_path / "r", "--workers", "1", "--set", "max_steps=4",
                          "--set", "batch_size=2", "--set", "val_every=0"), data,
                   text="not a readable image")
    assert "Traceback" not in line and "worker" not in line
