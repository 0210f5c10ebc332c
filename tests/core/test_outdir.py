"""clutterkit.outdir: the refusal of a non-empty --out names only the flags the command has."""

import pytest

from clutterkit.errors import UserError
from clutterkit.outdir import check_dir, claim_dir


def _claimed(tmp_path, kind):
    out = tmp_path / "out"
    claim = claim_dir(out, kind, owned=["a.txt"])
    (out / "a.txt").write_text("x")
    claim.release()
    return out


def test_a_refused_folder_offers_resume_only_to_a_command_that_has_it(tmp_path):
    out = _claimed(tmp_path, "export")
    with pytest.raises(UserError) as without:
        check_dir(out, "export", owned=["a.txt"])          # a command with no --resume
    assert "--overwrite" in str(without.value) and "--resume" not in str(without.value)
    with pytest.raises(UserError) as with_flag:
        check_dir(out, "export", owned=["a.txt"], resume=False)
    assert "--resume to continue it" in str(with_flag.value)
    assert check_dir(out, "export", owned=["a.txt"], overwrite=True) == "replaced"
    assert check_dir(out, "export", owned=["a.txt"], resume=True) == "resumed"
