import os

import numpy as np
import pytest

from skyroute.classes import default_costs, id_of
from skyroute.errors import SkyrouteError
from skyroute.io.costs import parse_class_costs, read_class_costs
from skyroute.io.outdir import StagedDir, staged_dir


def test_costs_top_level_and_table(tmp_path):
    c = parse_class_costs("building = inf\nsidewalk = 3\n")
    expect = default_costs()
    expect[id_of("building")] = np.inf
    expect[id_of("sidewalk")] = 3.0
    assert np.array_equal(c, expect)
    p = tmp_path / "c.toml"
    p.write_text("[costs]\nroad = 0.5\n")
    c = read_class_costs(p)
    assert c[id_of("road")] == 0.5 and c[id_of("building")] == default_costs()[id_of("building")]


@pytest.mark.parametrize("text, match", [
    ("bridge = 3\n", "unknown class 'bridge'"),
    ("road = = 1\n", "not valid TOML"),
    ("road = -1\n", ">= 0"),
    ("road = 'cheap'\n", "must be a number or inf, got 'cheap'"),
    ("road = [1, 2]\n", "must be a number"),
    ("costs = 3\n", "must be a table"),
])
def test_costs_errors(text, match):
    with pytest.raises(SkyrouteError, match=match):
        parse_class_costs(text, name="c.toml")


def test_costs_file_errors(tmp_path):
    with pytest.raises(SkyrouteError, match="not found"):
        read_class_costs(tmp_path / "none.toml")
    (tmp_path / "b.toml").write_bytes(b"\xff\xfe road = 1")
    with pytest.raises(SkyrouteError, match="UTF-8"):
        read_class_costs(tmp_path / "b.toml")


def test_staged_dir_commits_all(tmp_path):
    target = tmp_path / "a" / "b"
    with staged_dir(target) as out:
        out.write_text("x.txt", "1")
        out.write_bytes("y.bin", b"2")
        assert not (target / "x.txt").exists()
    assert sorted(p.name for p in target.iterdir()) == ["x.txt", "y.bin"]


def test_staged_dir_error_leaves_nothing(tmp_path):
    target = tmp_path / "new" / "out"
    with pytest.raises(RuntimeError):
        with staged_dir(target) as out:
            out.write_text("x.txt", "1")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []  # created folders removed again
    existing = tmp_path / "old"
    existing.mkdir()
    (existing / "keep.txt").write_text("k")
    with pytest.raises(KeyboardInterrupt):
        with staged_dir(existing) as out:
            out.write_text("x.txt", "1")
            raise KeyboardInterrupt
    assert [p.name for p in existing.iterdir()] == ["keep.txt"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_staged_dir_not_writable(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(SkyrouteError, match="not writable"):
            StagedDir(ro).open()
        with pytest.raises(SkyrouteError, match="not writable"):
            StagedDir(ro / "sub").open()
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o700)


def test_staged_dir_unwritable_even_as_root(tmp_path, monkeypatch):
    import tempfile

    def deny(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkdtemp", deny)
    with pytest.raises(SkyrouteError, match="not writable"):
        StagedDir(tmp_path / "new" / "out").open()
    assert list(tmp_path.iterdir()) == []


def test_staged_dir_below_a_file(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(SkyrouteError, match="cannot write to output folder"):
        StagedDir(tmp_path / "f" / "sub").open()


def test_staged_dir_target_is_a_file(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(SkyrouteError, match="not a folder"):
        StagedDir(tmp_path / "f").open()
