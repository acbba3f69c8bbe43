"""Config overrides and atomic outputs."""

import dataclasses
import os
import signal

import pytest

from irujax import atomic
from irujax.config import apply_overrides, from_dict, to_dict
from irujax.errors import ConfigError, OutputExistsError


@dataclasses.dataclass(frozen=True)
class Inner:
    eps: float = 0.5
    min_points: int = 3

    def __post_init__(self):
        if self.eps <= 0:
            raise ValueError("eps must be > 0")


@dataclasses.dataclass(frozen=True)
class Outer:
    inner: Inner = Inner()
    frames: int = 10
    name: str = "x"
    bands: tuple[float, ...] = (15.0, 25.0)
    gate: bool = True


def test_dotted_overrides_and_validation():
    cfg = apply_overrides(Outer(), ["inner.eps=0.8", "frames=50", "name=fusion", "bands=[1, 2]"])
    assert cfg == Outer(Inner(0.8, 3), 50, "fusion", (1, 2))
    with pytest.raises(ConfigError, match="inner.eps"):
        apply_overrides(Outer(), ["inner.eps=-1"])
    with pytest.raises(ConfigError, match="unknown config field"):
        apply_overrides(Outer(), ["inner.nope=1"])
    with pytest.raises(ConfigError, match="expected int"):
        apply_overrides(Outer(), ["frames=abc"])


@pytest.mark.parametrize("text,want", [("true", True), ("False", False), ("TRUE", True),
                                       ("false", False), ("True", True)])
def test_bool_overrides_take_either_spelling(text, want):
    assert apply_overrides(Outer(gate=not want), [f"gate={text}"]).gate is want


@pytest.mark.parametrize("text", ["1", "yes", "0", "'true'x"])
def test_bool_overrides_refuse_other_values(text):
    with pytest.raises(ConfigError, match="expected true/false"):
        apply_overrides(Outer(), [f"gate={text}"])


def test_dict_round_trip():
    cfg = Outer(Inner(0.7, 5), 3, "y", (1.0,), False)
    assert from_dict(Outer, to_dict(cfg)) == cfg
    with pytest.raises(ConfigError):
        from_dict(Outer, {"bogus": 1})


def test_output_directory_is_atomic(tmp_path):
    out = tmp_path / "out"
    with atomic.output_directory(out) as tmp:
        (tmp / "a.txt").write_text("1")
        assert not out.exists()
    assert (out / "a.txt").read_text() == "1"
    with pytest.raises(OutputExistsError):
        with atomic.output_directory(out):
            pass
    with pytest.raises(RuntimeError):
        with atomic.output_directory(out, force=True) as tmp:
            (tmp / "b.txt").write_text("2")
            raise RuntimeError("boom")
    assert sorted(p.name for p in out.iterdir()) == ["a.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no leftovers
    with atomic.output_directory(out, force=True) as tmp:
        (tmp / "c.txt").write_text("3")
    assert sorted(p.name for p in out.iterdir()) == ["c.txt"]


def test_output_directory_cleans_up_on_sigterm(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        with atomic.output_directory(out) as tmp:
            (tmp / "partial").write_text("x")
            os.kill(os.getpid(), signal.SIGTERM)
    assert list(tmp_path.iterdir()) == []


def test_write_json_refuses_nan(tmp_path):
    with pytest.raises(ValueError):
        atomic.write_json(tmp_path / "x.json", {"a": float("nan")})
    assert list(tmp_path.iterdir()) == []
