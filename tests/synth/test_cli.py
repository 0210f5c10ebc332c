"""The synth commands through typer's CliRunner: happy paths and bad input (exit 2, one line)."""

import json

from typer.testing import CliRunner

from clutterkit.cli import app

from .conftest import tree_digest

runner = CliRunner()
SMALL = ["--set", "size=[96,96]", "--set", "instances=[3,4]", "--quiet"]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def error_line(result):
    lines = [ln for ln in result.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, result.output
    assert lines[0].startswith("error: ")
    return lines[0]


def test_plants_show_card_validate_merge(tmp_path):
    result = invoke("synth", "plants", "--out", tmp_path / "d", "--num", 6, "--workers", 1, *SMALL)
    assert result.exit_code == 0, result.output
    assert "wrote 6 images" in result.output and "images/s" in result.output
    assert invoke("validate", tmp_path / "d").exit_code == 0
    result = invoke("validate", tmp_path / "d", "--quick", "--workers", 1)
    assert result.exit_code == 0 and "valid (quick check)" in result.output
    (tmp_path / "d" / "card.md").unlink()
    assert invoke("card", tmp_path / "d").exit_code == 0
    assert "Occluded plants (complex occlusion)" in (tmp_path / "d" / "card.md").read_text()
    result = invoke("show", tmp_path / "d", "--num", 4, "--out", tmp_path / "sheet.png")
    assert result.exit_code == 0 and (tmp_path / "sheet.png").stat().st_size > 1000
    for k in (1, 2):
        result = invoke("synth", "plants", "--out", tmp_path / f"s{k}", "--num", 6,
                        "--shard", f"{k}/2", "--workers", 1, *SMALL)
        assert result.exit_code == 0, result.output
    result = invoke("synth", "merge", tmp_path / "s1", tmp_path / "s2", "--out", tmp_path / "m")
    assert result.exit_code == 0, result.output
    assert tree_digest(tmp_path / "m") == tree_digest(tmp_path / "d")


def test_occupied_out_is_refused_and_untouched(tmp_path):
    out = tmp_path / "d"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    result = invoke("synth", "plants", "--out", out, "--num", 2, *SMALL)
    assert result.exit_code == 2
    assert "not empty" in error_line(result)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_unknown_config_key_is_one_line(tmp_path):
    result = invoke("synth", "plants", "--out", tmp_path / "d", "--num", 2, "--set",
                    "oos.metrc=bbox", "--quiet")
    assert result.exit_code == 2
    assert "did you mean oos.metric" in error_line(result)
    assert not (tmp_path / "d").exists()


def test_missing_and_malformed_sources(tmp_path):
    result = invoke("synth", "plants", "--out", tmp_path / "d", "--source",
                    f"coco:{tmp_path / 'nope.json'}", "--quiet")
    assert result.exit_code == 2 and "does not exist" in error_line(result)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"images": [], "categories": [], "annotations": [{"id": 1}]}))
    result = invoke("synth", "plants", "--out", tmp_path / "d", "--source", f"coco:{bad}",
                    "--quiet")
    assert result.exit_code == 2
    assert "bad.json: annotations[0]: missing field 'category_id'" in error_line(result)
    bad.write_text("{")
    result = invoke("synth", "plants", "--out", tmp_path / "d", "--source", f"coco:{bad}")
    assert result.exit_code == 2 and "bad.json: not valid JSON" in error_line(result)
    assert not (tmp_path / "d").exists()


def test_validate_lists_every_problem_then_one_error_line(tmp_path):
    result = invoke("synth", "plants", "--out", tmp_path / "d", "--num", 3, "--workers", 1, *SMALL)
    assert result.exit_code == 0, result.output
    for name in ("000000.png", "000002.png"):
        (tmp_path / "d" / "images" / name).unlink()
    result = invoke("validate", tmp_path / "d", "--quick")
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2 and lines[-1].startswith("error: ")
    assert sum("000000.png" in ln for ln in lines[:-1]) == 1
    assert sum("000002.png" in ln for ln in lines[:-1]) == 1


def test_validate_and_shard_errors(tmp_path):
    result = invoke("validate", tmp_path)
    assert result.exit_code == 2 and "not a clutterkit dataset" in error_line(result)
    result = invoke("synth", "plants", "--out", tmp_path / "d", "--shard", "3/2", "--quiet")
    assert result.exit_code == 2 and "1 <= k <= N" in error_line(result)

