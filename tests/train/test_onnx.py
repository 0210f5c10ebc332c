"""train/onnx_export.py and train/onnx_predict.py: `clutterkit export onnx` and `clutterkit
predict M.onnx` give what the checkpoint gives (mask AP within 0.005, every box within 1 px,
GR-ConvNet's rectangle metric equal); bad input is one line, exit 2, nothing written.

The runs are trained through the CLI for a few steps at 64 px (Mask R-CNN, YOLACT++ without
DCN) or 48 px (GR-ConvNet), with score thresholds at 0 so every model returns its full cap
of detections: the comparison covers dozens of detections per model, not an empty list.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import onnx  # the dev extra installs onnx and onnxruntime: a missing one fails, never skips
import onnxruntime  # noqa: F401
import pytest
import torch
from pycocotools import mask as mask_utils
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.dataset import Instance, Sample, make_manifest, write_annotations, write_sample

REPO = Path(__file__).resolve().parents[2]


def _invoke(*args: str):
    return CliRunner().invoke(app, [str(a) for a in args])


def _train(model: str, data: Path, out: Path, config: str, sets: list[str]) -> Path:
    args = ["train", model, "--data", data, "--out", out, "--quiet", "--config",
            REPO / "configs" / "train" / config, "--device", "cpu", "--workers", "0"]
    for s in sets:
        args += ["--set", s]
    result = _invoke(*args)
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def detector_data(tmp_path_factory, dataset_builder) -> Path:
    """4 train, 1 val, 3 test images of 80 px, 1–3 shapes each."""
    return dataset_builder(tmp_path_factory.mktemp("onnx") / "D", num_train=4, num_val=1,
                           num_test=3, channels=False, seed=5)


@pytest.fixture(scope="module")
def maskrcnn_run(detector_data, tmp_path_factory) -> Path:
    """configs/train/tiny.yaml's Mask R-CNN, 12 steps at 64 px, box_score_thresh 0 (after 4
    steps most masks are still empty; after 12 every one of the 60 test detections has
    pixels, so the masks are compared too), mask_threshold 0.4 (its logit shift, a forward
    hook, must reach the graph), a conv box head (box_head_convs 2), the mask head on the RoI's
    pixels (mask_pixels, as the plant preset)."""
    return _train("maskrcnn", detector_data, tmp_path_factory.mktemp("mr") / "R", "tiny.yaml", [
        "input_size=64", "max_steps=12", "batch_size=2", "val_every=0", "ckpt_every=12",
        "warmup_steps=0", "lr=0.03", "schedule=constant", "model.anchor_sizes=[8,16,32,64,128]",
        "model.rpn_batch_size_per_image=64", "model.box_batch_size_per_image=32",
        "model.box_score_thresh=0.0", "model.box_detections_per_img=20",
        "model.mask_threshold=0.4", "model.box_head_convs=2", "model.mask_pixels=true"])


@pytest.fixture(scope="module")
def yolact_run(detector_data, tmp_path_factory) -> Path:
    """configs/train/yolact_tiny.yaml (no DCN), narrower, 2 steps at 64 px, score threshold 0."""
    return _train("yolact", detector_data, tmp_path_factory.mktemp("yo") / "R", "yolact_tiny.yaml",
                  ["input_size=64", "model.input_size=64", "max_steps=2", "batch_size=2",
                   "val_every=0", "ckpt_every=2", "warmup_steps=0", "augment=none",
                   "model.fpn_channels=32", "model.num_prototypes=8",
                   "model.anchor_sizes=[8,16,32,64,128]", "model.score_threshold=0.0",
                   "model.max_detections=30"])


@pytest.fixture(scope="module")
def exported(request, tmp_path_factory) -> dict[str, tuple[Path, Path, str]]:
    """Model name → (run, its ONNX file, the export command's output), exported once on first
    use through ``clutterkit export onnx``."""
    folder = tmp_path_factory.mktemp("exported")

    class Exports(dict):
        def __missing__(self, model: str):
            run = request.getfixturevalue(f"{model}_run")
            out = folder / f"{model}.onnx"
            result = _invoke("export", "onnx", run, "--out", out, "--quiet")
            assert result.exit_code == 0, result.output
            self[model] = (run, out, result.output)
            return self[model]

    return Exports()


def _predict(source: Path, data: Path, out: Path, *extra: str):
    result = _invoke("predict", source, "--data", data, "--split", "test", "--out", out,
                     "--device", "cpu", "--score-threshold", "0", "--quiet", *extra)
    assert result.exit_code == 0, result.output
    return result


def _matched(a: list[dict], b: list[dict]) -> list[tuple[dict, dict]]:
    """Each detection of ``a`` paired with the detection of ``b`` of the same image and
    category whose box is nearest (max corner difference); scores may tie, so order alone
    cannot pair them."""
    pairs = []
    for x in a:
        same = [y for y in b if (y["image_id"], y["category_id"]) == (x["image_id"],
                                                                     x["category_id"])]
        assert same, x
        corners = np.array([x["bbox"][0], x["bbox"][1], x["bbox"][0] + x["bbox"][2],
                            x["bbox"][1] + x["bbox"][3]])

        def distance(y, corners=corners, score=x["score"]):
            c = np.array([y["bbox"][0], y["bbox"][1], y["bbox"][0] + y["bbox"][2],
                          y["bbox"][1] + y["bbox"][3]])
            return float(np.abs(c - corners).max()) + abs(y["score"] - score)

        pairs.append((x, min(same, key=distance)))
    return pairs


def _assert_same_predictions(ckpt_dir: Path, onnx_dir: Path, min_detections: int) -> None:
    a = json.loads((ckpt_dir / "results.json").read_text())
    b = json.loads((onnx_dir / "results.json").read_text())
    assert len(a) == len(b) >= min_detections
    pairs = _matched(a, b)
    assert len({id(y) for _, y in pairs}) == len(b)  # one to one
    differ, pixels = 0, 0
    for x, y in pairs:
        ex, ey = np.array(x["bbox"]), np.array(y["bbox"])
        corners = np.abs(np.r_[ex[:2], ex[:2] + ex[2:]] - np.r_[ey[:2], ey[:2] + ey[2:]])
        assert corners.max() <= 1.0, (x, y)
        assert abs(x["score"] - y["score"]) < 1e-3
        mx, my = mask_utils.decode(x["segmentation"]), mask_utils.decode(y["segmentation"])
        differ += int((mx != my).sum())
        pixels += int((mx | my).sum())
    assert pixels > 0 and differ <= 0.01 * pixels  # masks agree to 1 % of their pixels


def _ap_lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith(("AP ", "bbox AP"))]


def _ap_values(output: str) -> np.ndarray:
    return np.array([float(v) for line in _ap_lines(output) for v in line.split()
                     if v.replace(".", "", 1).isdigit()])


@pytest.mark.parametrize("model", ["maskrcnn", "yolact"])
def test_onnx_predicts_what_the_checkpoint_predicts(model, exported, detector_data, tmp_path):
    run, out, output = exported[model]
    assert f"exported {model}" in output and "opset 17" in output
    props = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert props["model"] == model and props["input_kind"] == "rgb"
    assert json.loads(props["input_channels"]) == ["red", "green", "blue"]
    assert json.loads(props["input_mean"]) == pytest.approx([0.485, 0.456, 0.406])
    assert json.loads(props["input_std"]) == pytest.approx([0.229, 0.224, 0.225])
    assert props["input_size"] == "64"
    assert [c["name"] for c in json.loads(props["categories"])] == ["box", "disc"]
    assert json.loads(props["label_to_category"]) == {"1": 1, "2": 2}

    torch_out = _predict(run, detector_data, tmp_path / "P1", "--ap").output
    onnx_out = _predict(out, detector_data, tmp_path / "P2", "--ap").output
    assert "onnxruntime" in onnx_out
    _assert_same_predictions(tmp_path / "P1", tmp_path / "P2", min_detections=40)
    ap_torch, ap_onnx = _ap_values(torch_out), _ap_values(onnx_out)
    assert ap_torch.size == ap_onnx.size > 10
    assert np.abs(ap_torch - ap_onnx).max() <= 0.005
    record = json.loads((tmp_path / "P2" / "predict.json").read_text())
    assert record["onnx"] == str(out) and record["checkpoint"].endswith(".pt")
    timing = json.loads((tmp_path / "P2" / "timing.json").read_text())
    assert timing["provider"] == "CPUExecutionProvider" and timing["images"] == 3
    pan1 = json.loads((tmp_path / "P1" / "panoptic.json").read_text())["annotations"]
    pan2 = json.loads((tmp_path / "P2" / "panoptic.json").read_text())["annotations"]
    assert [len(r["segments_info"]) for r in pan1] == [len(r["segments_info"]) for r in pan2]


def test_the_graph_takes_other_sizes_and_empty_outputs(exported, yolact_run, tmp_path):
    """H, W are dynamic; a model with no detection above the threshold gives empty arrays."""
    import onnxruntime as ort

    from clutterkit.train.checkpoint import load_checkpoint, save_checkpoint
    from clutterkit.train.onnx_export import export_run
    from clutterkit.train.predict import model_from_checkpoint

    for model_name in ("maskrcnn", "yolact"):
        run, path, _ = exported[model_name]
        session = ort.InferenceSession(str(path))
        model = model_from_checkpoint(load_checkpoint(run / "checkpoints" / "last.pt")).eval()
        image = torch.rand(3, 72, 96, generator=torch.Generator().manual_seed(1))
        boxes, labels, scores, masks = session.run(None, {"image": image[None].numpy()})
        with torch.no_grad():
            ref = model([image])[0]
        assert masks.shape[1:] == (1, 72, 96) and len(boxes) == len(ref["boxes"]) > 0
        order = np.argsort(-scores, kind="stable")
        ref_order = torch.argsort(ref["scores"], descending=True, stable=True).numpy()
        assert np.abs(np.sort(scores) - np.sort(ref["scores"].numpy())).max() < 1e-4
        assert np.abs(boxes[order][:5] - ref["boxes"].numpy()[ref_order][:5]).max() < 0.5
    # a threshold no class score reaches: the graph returns no detection, predict writes none
    ckpt = load_checkpoint(yolact_run / "checkpoints" / "last.pt")
    ckpt.pop("checksum")
    ckpt["config"]["model"]["score_threshold"] = 1.0
    silent = tmp_path / "silent"
    shutil.copytree(yolact_run, silent)
    save_checkpoint(ckpt, silent / "checkpoints" / "last.pt")
    export_run(silent, tmp_path / "silent.onnx")
    session = ort.InferenceSession(str(tmp_path / "silent.onnx"))
    outputs = session.run(None, {"image": np.random.default_rng(0).random((1, 3, 64, 64),
                                                                           np.float32)})
    assert [o.shape[0] for o in outputs] == [0, 0, 0, 0]


SIZE = 48
K = [[60.0, 0.0, (SIZE - 1) / 2], [0.0, 60.0, (SIZE - 1) / 2], [0.0, 0.0, 1.0]]


def _grasp_set(root: Path) -> Path:
    """Bright bars on a dark table, one labelled grasp across each (4 train, 1 val, 3 test)."""
    parts, counts = [], (("train", 4), ("val", 1), ("test", 3))
    for index, split in enumerate(s for s, n in counts for _ in range(n)):
        rng = np.random.default_rng(index)
        image = np.full((SIZE, SIZE, 3), 30, np.uint8)
        depth = np.full((SIZE, SIZE), 750, np.uint16)
        cx, cy = (int(v) for v in rng.integers(14, SIZE - 14, 2))
        mask = np.zeros((SIZE, SIZE), bool)
        mask[cy - 4:cy + 5, cx - 10:cx + 11] = True
        image[mask], depth[mask] = (220, 200, 60), 700
        grasp = [float(cx), float(cy), 12.0, 5.0, 90.0]
        parts.append(write_sample(root, index, split, Sample(
            image=image, instances=[Instance(1, mask, mask, {"grasps": [grasp]})],
            channels={"depth": depth}, fields={"camera": {"K": K}})))
    cats = [{"id": 1, "name": "bar", "supercategory": "thing", "isthing": 1}]
    manifest = make_manifest("test-grasps", {"grasps": {"gripper": {"finger_width": 0.006}}},
                             0, cats, dict(counts), created="2026-01-01T00:00:00Z")
    write_annotations(root, manifest, parts)
    return root


@pytest.fixture(scope="module")
def grasp_run(tmp_path_factory) -> tuple[Path, Path]:
    """(run, data): GR-ConvNet tiny with 4 channels, 3 steps on 24-px crops, rgbd."""
    root = tmp_path_factory.mktemp("grasp")
    data = _grasp_set(root / "D")
    run = _train("grconvnet", data, root / "R", "grconvnet_tiny.yaml", [
        "max_steps=3", "batch_size=2", "input_size=24", "val_every=3", "ckpt_every=3",
        "model.channels=4"])
    return run, data


def test_grconvnet_onnx_scores_the_rectangle_metric_of_its_checkpoint(grasp_run, tmp_path):
    run, data = grasp_run
    out = tmp_path / "g.onnx"
    result = _invoke("export", "onnx", run, "--out", out)
    assert result.exit_code == 0, result.output
    props = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert props["task"] == "grasp" and props["input_kind"] == "rgbd"
    assert props["input_size"] == "0" and json.loads(props["grasps"])["width_scale"] == 50.0
    lines = []
    for source, name in ((run, "P1"), (out, "P2")):
        result = _invoke("predict", source, "--split", "test", "--out", tmp_path / name)
        assert result.exit_code == 0, result.output
        lines.append(result.output.splitlines()[0].split(";")[0])
    assert lines[0] == lines[1] and "on 3 labelled instances" in lines[0]
    m1, m2 = (json.loads((tmp_path / n / "metrics.json").read_text()) for n in ("P1", "P2"))
    assert m1["rectangle_accuracy"] == m2["rectangle_accuracy"]
    assert m1["grid"]["accuracy"] == m2["grid"]["accuracy"]
    g1, g2 = (json.loads((tmp_path / n / "grasps.json").read_text()) for n in ("P1", "P2"))
    assert len(g1) == len(g2) == 3
    for a, b in zip(g1, g2, strict=True):
        assert a["annotation_id"] == b["annotation_id"]
        assert np.abs(np.array(a["rect"]) - np.array(b["rect"])).max() < 0.01


def _one_line_refusal(result, *words: str) -> None:
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1, result.output
    for word in words:
        assert word in result.output, result.output


def _patched_copy(run: Path, where: Path, edit) -> Path:
    """A copy of ``run`` whose checkpoints are changed by ``edit(ckpt)`` (re-stamped)."""
    from clutterkit.train.checkpoint import load_checkpoint, save_checkpoint

    shutil.copytree(run, where)
    for path in (where / "checkpoints").glob("*.pt"):
        ckpt = load_checkpoint(path)
        ckpt.pop("checksum")
        edit(ckpt)
        save_checkpoint(ckpt, path)
    return where


def test_bad_input_is_one_line_and_writes_nothing(yolact_run, grasp_run, detector_data,
                                                  tmp_path, monkeypatch):
    out = tmp_path / "x" / "m.onnx"
    _one_line_refusal(_invoke("export", "onnx", detector_data, "--out", out),
                      "not a clutterkit run folder")
    _one_line_refusal(_invoke("export", "onnx", tmp_path / "nope", "--out", out),
                      "no such run folder")
    dcn = _patched_copy(yolact_run, tmp_path / "dcn",
                        lambda c: c["config"]["model"].update(dcn=True))
    _one_line_refusal(_invoke("export", "onnx", dcn, "--out", out), "DCN", "model.dcn=false")
    adaptis = _patched_copy(yolact_run, tmp_path / "adaptis",
                            lambda c: c["meta"].update(model_name="adaptis"))
    _one_line_refusal(_invoke("export", "onnx", adaptis, "--out", out), "AdaptIS",
                      "iterative loop")
    run, data = grasp_run
    _one_line_refusal(_invoke("export", "onnx", run, "--out", out, "--input-size", "64"),
                      "whole images")
    assert not (tmp_path / "x").exists()

    first = _invoke("export", "onnx", run, "--out", out)
    assert first.exit_code == 0, first.output
    before = out.stat().st_mtime_ns
    _one_line_refusal(_invoke("export", "onnx", run, "--out", out), "--overwrite")
    assert out.stat().st_mtime_ns == before
    assert _invoke("export", "onnx", run, "--out", out, "--overwrite").exit_code == 0

    _one_line_refusal(_invoke("predict", out, "--split", "nosuch", "--out", tmp_path / "P"),
                      "nosuch")
    _one_line_refusal(_invoke("predict", out, "--checkpoint", "best", "--out", tmp_path / "P"),
                      "ONNX file")
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a model")
    _one_line_refusal(_invoke("predict", garbage, "--data", detector_data, "--out",
                              tmp_path / "P"), "not a readable ONNX model")
    plain = tmp_path / "plain.onnx"
    proto = onnx.load(str(out))
    del proto.metadata_props[:]
    onnx.save(proto, str(plain))
    _one_line_refusal(_invoke("predict", plain, "--data", detector_data, "--out",
                              tmp_path / "P"), "not a clutterkit ONNX file")
    assert not (tmp_path / "P").exists()

    monkeypatch.setitem(sys.modules, "onnx", None)  # `import onnx` now raises ImportError
    _one_line_refusal(_invoke("export", "onnx", run, "--out", tmp_path / "y.onnx"),
                      "pip install 'clutterkit[onnx]'")
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    _one_line_refusal(_invoke("predict", out, "--out", tmp_path / "P"),
                      "pip install 'clutterkit[onnx]'")
    assert not (tmp_path / "y.onnx").exists() and not (tmp_path / "P").exists()


def test_export_help_imports_no_torch_nor_onnx():
    import subprocess

    probe = ("import sys\nfrom clutterkit.cli import main\nsys.argv = ['clutterkit', 'export', "
             "'onnx', '--help']\ntry:\n    main()\nexcept SystemExit:\n    pass\n"
             "print([m for m in ('torch', 'onnx', 'onnxruntime') if m in sys.modules])")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert "--input-size" in done.stdout and done.stdout.strip().splitlines()[-1] == "[]"
