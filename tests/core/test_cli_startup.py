"""Start-up of the `clutterkit` command: what it imports, how it reports errors, its flags.

What a command imports is checked in a fresh interpreter (this test process has imported
everything already). Nothing here is timed: the import set is what makes start-up slow.
"""

import json
import subprocess
import sys
import textwrap

from typer.testing import CliRunner

from clutterkit.cli import app

HEAVY = ("torch", "torchvision", "albumentations", "pybullet", "pyrender")

PROBE = textwrap.dedent("""
    import json, sys
    args = json.loads(sys.argv[1])
    from clutterkit.cli import main
    sys.argv = ["clutterkit", *args]
    try:
        main()
    except SystemExit as stop:
        code = stop.code
    else:
        code = 0
    print(json.dumps({{"code": code, "loaded": [m for m in {heavy!r} if m in sys.modules]}}))
""").format(heavy=list(HEAVY))


def imported(args: list[str]) -> dict:
    """Run ``clutterkit ARGS`` in a fresh interpreter; its exit code and heavy modules loaded."""
    done = subprocess.run([sys.executable, "-c", PROBE, json.dumps(args)], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_help_imports_no_heavy_library():
    for args in (["--help"], ["synth", "plants", "--help"]):
        result = imported(args)
        assert result == {"code": 0, "loaded": []}, (args, result)


def test_generating_plants_imports_no_torch(tmp_path):
    result = imported(["synth", "plants", "--out", str(tmp_path / "d"), "--num", "2",
                       "--workers", "1", "--set", "size=[64,64]", "--quiet"])
    assert result == {"code": 0, "loaded": []}
    assert (tmp_path / "d" / "dataset.json").is_file()


def test_debug_flag_shows_the_traceback_and_the_error_line(tmp_path):
    runner = CliRunner()
    plain = runner.invoke(app, ["validate", str(tmp_path)])
    assert plain.exit_code == 2 and "Traceback" not in plain.output
    debug = runner.invoke(app, ["--debug", "validate", str(tmp_path)])
    assert debug.exit_code == 2 and "Traceback" in debug.output
    assert debug.output.strip().splitlines()[-1] == plain.output.strip()


def test_help_is_plain_text_with_brackets_kept_and_no_bool_metavar():
    runner = CliRunner()
    text = runner.invoke(app, ["synth", "plants", "--help"], terminal_width=200).output
    assert "default_rng([seed, i])" in text
    assert "<bool>" not in text and "╭" not in text
    assert "--set oos.range" in text
    for name in ("ycb", "cucumbers"):
        text = runner.invoke(app, ["synth", name, "--help"], terminal_width=200).output
        assert "oos.range" not in text and "--set" in text
    text = runner.invoke(app, ["validate", "--help"], terminal_width=200).output
    assert "{dataset}" not in text and "DATASET" in text
    assert "--install-completion" in runner.invoke(app, ["--help"]).output
