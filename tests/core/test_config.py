from dataclasses import dataclass, field

import pytest

from clutterkit.config import load_config, parse_set, to_dict
from clutterkit.errors import UserError


@dataclass
class Inner:
    metric: str = "bbox"
    range: tuple[float, float] | None = None


@dataclass
class Outer:
    size: tuple[int, int] = (64, 64)
    rate: float = 0.5
    inner: Inner = field(default_factory=Inner)


def test_precedence_defaults_file_set(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("rate: 0.25\ninner:\n  metric: convex\n")
    cfg = load_config(Outer, path, ["inner.range=[0.1, 0.3]", "rate=1"])
    assert cfg.rate == 1.0 and isinstance(cfg.rate, float)
    assert cfg.inner.metric == "convex" and cfg.inner.range == (0.1, 0.3)
    assert to_dict(cfg)["inner"]["range"] == [0.1, 0.3]


def test_unknown_key_names_the_closest():
    with pytest.raises(UserError, match="inner.metrc.*did you mean inner.metric"):
        load_config(Outer, None, ["inner.metrc=bbox"])


def test_wrong_type_names_the_key():
    with pytest.raises(UserError, match="'rate'.*number"):
        load_config(Outer, None, ["rate=fast"])
    with pytest.raises(UserError, match=r"'size'.*2 values"):
        load_config(Outer, None, ["size=[1,2,3]"])


def test_set_is_yaml_not_eval():
    assert parse_set("a.b=[1, 2]") == (["a", "b"], [1, 2])
    assert parse_set("a=__import__('os')") == (["a"], "__import__('os')")
    with pytest.raises(UserError):
        parse_set("novalue")


@dataclass
class Ranged:
    scale: float = field(default=1.0, metadata={"min": 0.0})
    size: tuple[int, int] = field(default=(8, 8), metadata={"min": 1, "max": 64})
    mode: str = field(default="a", metadata={"choices": ("a", "b")})
    optional: float | None = field(default=None, metadata={"min": 0.0})


@dataclass
class BadDefault:
    rate: float = field(default=2.0, metadata={"max": 1.0})


@dataclass
class HoldsBadDefault:
    inner: BadDefault = field(default_factory=BadDefault)


def test_ranges_are_inclusive_and_none_is_not_checked():
    cfg = load_config(Ranged, None, ["scale=0", "size=[1, 64]", "mode=b", "optional=null"])
    assert (cfg.scale, cfg.size, cfg.mode, cfg.optional) == (0.0, (1, 64), "b", None)
    with pytest.raises(UserError, match=r"^config key 'size\[1\]': 65 is above its maximum 64$"):
        load_config(Ranged, None, ["size=[1, 65]"])
    with pytest.raises(UserError, match=r"^config key 'optional': -1.0 is below its minimum"):
        load_config(Ranged, None, ["optional=-1"])


def test_defaults_are_checked_too_in_nested_dataclasses():
    # A default outside its own range is a bug in the config class: caught on every load.
    with pytest.raises(UserError, match=r"^config key 'inner.rate': 2.0 is above its maximum"):
        load_config(HoldsBadDefault)
