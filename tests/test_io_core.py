import json

import pytest
import torch

from skyroute.errors import SkyrouteError
from skyroute.io.atomic import atomic_path, write_text
from skyroute.io.weights import load_weights, save_weights


def test_atomic_write_leaves_nothing_on_error(tmp_path):
    target = tmp_path / "a.txt"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    write_text(target, "whole")
    assert target.read_text() == "whole" and len(list(tmp_path.iterdir())) == 1


def test_weights_roundtrip_and_checksum(tmp_path):
    path = tmp_path / "m.safetensors"
    save_weights({"w": torch.arange(6.0).reshape(2, 3)}, path, {"name": "m"})
    tensors, card = load_weights(path)
    assert torch.equal(tensors["w"], torch.arange(6.0).reshape(2, 3)) and card["name"] == "m"
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(SkyrouteError, match="checksum mismatch"):
        load_weights(path)


def test_truncated_weights_are_a_clear_error(tmp_path):
    path = tmp_path / "m.safetensors"
    save_weights({"w": torch.ones(100)}, path, {})
    path.write_bytes(path.read_bytes()[:20])
    card = json.loads(path.with_suffix(".json").read_text())
    from skyroute.io.weights import sha256_of
    card["sha256"] = sha256_of(path)
    path.with_suffix(".json").write_text(json.dumps(card))
    with pytest.raises(SkyrouteError, match="cannot read weights"):
        load_weights(path)
    with pytest.raises(SkyrouteError, match="not found"):
        load_weights(tmp_path / "none.safetensors")


def test_atomic_write_gives_normal_permissions(tmp_path):
    import os
    import stat

    target = tmp_path / "b.txt"
    write_text(target, "x")
    mode = stat.S_IMODE(os.stat(target).st_mode)
    mask = os.umask(0)
    os.umask(mask)
    assert mode == 0o666 & ~mask


def test_a_failed_write_names_the_file_asked_for_and_leaves_nothing(tmp_path):
    """A full disk raises an OSError naming no file (or the temporary one): the error says
    which output could not be written, and neither the output nor the temporary is left."""
    import errno

    target = tmp_path / "out" / "a.json"  # its folder is made
    with pytest.raises(SkyrouteError, match=f"cannot write {target}: No space left"):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert list((tmp_path / "out").iterdir()) == []


@pytest.mark.parametrize("where, match", [
    (lambda d: d / "f.txt" / "a.json", "f.txt is a file, not a folder"),
    (lambda d: d / "sub", "is a folder, not a file"),
], ids=["under-a-file", "onto-a-folder"])
def test_an_unwritable_output_is_refused_before_any_work(tmp_path, where, match):
    from skyroute.io.atomic import check_writable

    (tmp_path / "f.txt").write_text("x")
    (tmp_path / "sub").mkdir()
    with pytest.raises(SkyrouteError, match=match):
        check_writable(where(tmp_path))
    with pytest.raises(SkyrouteError, match=match):
        write_text(where(tmp_path), "y")
    assert check_writable(tmp_path / "new" / "deeper" / "a.json").name == "a.json"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.txt", "sub"]  # nothing made
