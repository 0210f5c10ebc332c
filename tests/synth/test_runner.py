import pytest

from clutterkit.errors import UserError
from clutterkit.synth.plants import build_generator
from clutterkit.synth.runner import RunOptions, run, shard_indices
from clutterkit.validate import check

from .conftest import tree_digest

SETS = ["size=[96,96]", "instances=[3,5]"]
NUM = 10


def generate(out, **kw):
    options = RunOptions(out=out, num=NUM, seed=3, progress=False, **kw)
    return run(build_generator(None, SETS), options)


def test_workers_do_not_change_bytes(tmp_path):
    generate(tmp_path / "w1", workers=1)
    generate(tmp_path / "w2", workers=2)
    one, two = tree_digest(tmp_path / "w1"), tree_digest(tmp_path / "w2")
    # images, panoptic PNGs, 6 JSON, manifest, card, the outdir marker
    assert len(one) == 2 * NUM + 9 and ".clutterkit.json" in one
    assert one == two
    assert check(tmp_path / "w1") == []


def test_shards_merged_equal_one_run(tmp_path):
    from clutterkit.merge import merge
    from clutterkit.synth.card import write_card

    generate(tmp_path / "full")
    generate(tmp_path / "s1", shard=(1, 2))
    generate(tmp_path / "s2", shard=(2, 2))
    merge([tmp_path / "s1", tmp_path / "s2"], tmp_path / "merged")
    write_card(tmp_path / "merged")
    full = tree_digest(tmp_path / "full")
    full.pop(".clutterkit.json")  # the library merge claims no folder: no outdir marker
    assert full == tree_digest(tmp_path / "merged")


def test_interrupted_run_resumed_equals_one_run(tmp_path):
    generate(tmp_path / "full")

    class Interrupting:
        """The plant generator, killed while making image 6."""

        def __init__(self):
            self.inner = build_generator(None, SETS)
            self.name, self.config = self.inner.name, self.inner.config
            self.categories, self.plan = self.inner.categories, self.inner.plan
            self.manifest_fields = self.inner.manifest_fields

        def generate(self, index, rng, plan):
            if index == 6:
                raise KeyboardInterrupt
            return self.inner.generate(index, rng, plan)

    with pytest.raises(KeyboardInterrupt):
        run(Interrupting(), RunOptions(out=tmp_path / "cut", num=NUM, seed=3, progress=False))
    assert len(list((tmp_path / "cut" / ".parts").glob("*.json"))) == 6
    with pytest.raises(UserError, match="--resume"):
        generate(tmp_path / "cut")
    # a kill during an atomic write leaves a temp file beside its target: resume removes it
    (tmp_path / "cut" / "images" / ".000006.png.abc123.tmp").write_bytes(b"half a png")
    generate(tmp_path / "cut", resume=True)
    assert tree_digest(tmp_path / "full") == tree_digest(tmp_path / "cut")


def test_resume_refuses_other_settings(tmp_path):
    out = tmp_path / "d"
    out.mkdir()
    (out / ".run.json").write_text('{"generator": "plants", "seed": 99}')
    with pytest.raises(UserError, match="different"):
        generate(out, resume=True)


def test_overwrite_replaces_only_datasets(tmp_path):
    generate(tmp_path / "d")
    generate(tmp_path / "d", overwrite=True)
    assert check(tmp_path / "d") == []
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("precious")
    with pytest.raises(UserError, match="refusing"):
        generate(other, overwrite=True)
    assert (other / "notes.txt").read_text() == "precious"
    # a user's file put into a dataset folder is not the dataset's to delete
    (tmp_path / "d" / "notes.txt").write_text("mine")
    with pytest.raises(UserError, match="did not write there"):
        generate(tmp_path / "d", overwrite=True)
    assert (tmp_path / "d" / "notes.txt").read_text() == "mine"
    assert check(tmp_path / "d") == []


def test_splits_are_8_1_1_and_shards_partition():
    from clutterkit.rng import assign_exact

    labels = assign_exact(100, [8, 1, 1], 0, "split")
    assert [int((labels == k).sum()) for k in range(3)] == [80, 10, 10]
    blocks = [list(shard_indices(11, (k, 3))) for k in (1, 2, 3)]
    assert sum(blocks, []) == list(range(11))


def test_small_sets_give_every_split_an_image(tmp_path):
    summary = run(build_generator(None, SETS),
                  RunOptions(out=tmp_path / "six", num=6, seed=0, progress=False))
    assert summary.per_split == {"train": 4, "val": 1, "test": 1}
    assert check(tmp_path / "six") == []
