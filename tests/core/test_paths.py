"""The path convention of the format, as the README shows it to users: ``file_name`` is
relative to ``D/images/``, ``depth_file``/``fused_file`` to ``D``. The README's example runs
here exactly as written (the block after the README's example marker)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[2] / "README.md"
MARK = "<!-- example: cocodetection -->"


def readme_example() -> str:
    """The fenced Python block that follows ``MARK`` in the README."""
    text = README.read_text(encoding="utf-8")
    block = text[text.index(MARK):].split("```python\n", 1)[1]
    return block.split("```", 1)[0]



def test_the_readme_cocodetection_example_runs_as_written(tmp_path, monkeypatch,
                                                          make_toy_dataset):
    make_toy_dataset(tmp_path / "D", n=4)
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(readme_example(), scope)  # noqa: S102 - the README's own example, fixed text
    image, annotations, record, depth = (scope[k] for k in ("image", "annotations", "record",
                                                            "depth"))
    assert image.size == (record["width"], record["height"]) == (40, 32)
    assert image.mode == "RGB" and np.asarray(image).max() == 0  # image 1 is black
    assert [a["id"] for a in annotations] == [1, 2] and annotations[0]["occluded_by"] == [2]
    assert record["file_name"] == "000000.png" and record["depth_file"] == "depth/000000.png"
    assert depth.dtype == np.uint16 and int(depth[0, 0]) == 500
    assert len(scope["train"]) == 2  # images 1 and 4 are train
