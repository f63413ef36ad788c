import io
import os

import numpy as np
import pytest
from PIL import Image

from skyroute.errors import SkyrouteError
from skyroute.io.images import check_image_array, decode_image, read_image, write_png


def _png_bytes(arr, mode=None):
    buf = io.BytesIO()
    Image.fromarray(arr, mode=mode).save(buf, format="PNG")
    return buf.getvalue()


def test_rgb_png_roundtrip(tmp_path):
    rng = np.random.default_rng(0)
    arr = rng.integers(0, 256, (40, 30, 3), dtype=np.uint8)
    write_png(tmp_path / "a.png", arr)
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]
    out = read_image(tmp_path / "a.png")
    assert out.dtype == np.uint8 and np.array_equal(out, arr)
    assert out.flags.writeable and out.flags.c_contiguous  # torch.from_numpy needs writable


@pytest.mark.parametrize("mode", ["L", "RGBA", "P", "I;16"])
def test_other_modes_become_rgb(tmp_path, mode):
    grey = np.tile(np.arange(32, dtype=np.uint8) * 8, (20, 1))
    if mode == "L":
        img = Image.fromarray(grey)
    elif mode == "RGBA":
        img = Image.fromarray(np.dstack([grey, grey, grey, np.full_like(grey, 128)]))
    elif mode == "P":
        img = Image.fromarray(np.dstack([grey] * 3)).convert("P", dither=Image.Dither.NONE)
    else:
        img = Image.fromarray(grey.astype(np.uint16) * 256)
    img.save(tmp_path / "m.png")
    out = read_image(tmp_path / "m.png")
    assert out.shape == (20, 32, 3) and out.dtype == np.uint8
    # brightness order along a row survives every conversion
    assert np.all(np.diff(out[0, :, 0].astype(int)) >= 0) and out[0, -1, 0] > out[0, 0, 0]


def test_jpeg_is_read(tmp_path):
    arr = np.full((24, 24, 3), (200, 30, 60), np.uint8)
    Image.fromarray(arr).save(tmp_path / "a.jpg", quality=95)
    out = read_image(tmp_path / "a.jpg")
    assert out.shape == (24, 24, 3) and abs(int(out[5, 5, 0]) - 200) < 10


def test_missing_file(tmp_path):
    with pytest.raises(SkyrouteError, match="not found"):
        read_image(tmp_path / "nope.png")


def test_directory(tmp_path):
    with pytest.raises(SkyrouteError, match="directory"):
        read_image(tmp_path)


@pytest.mark.skipif(os.geteuid() == 0, reason="root can read any file")
def test_unreadable_file(tmp_path):
    p = tmp_path / "a.png"
    p.write_bytes(_png_bytes(np.zeros((20, 20, 3), np.uint8)))
    p.chmod(0)
    try:
        with pytest.raises(SkyrouteError, match="permission denied"):
            read_image(p)
    finally:
        p.chmod(0o600)


def test_unreadable_file_message(tmp_path, monkeypatch):
    # the same path as a chmod 0 file, also when the tests run as root
    from pathlib import Path

    p = tmp_path / "a.png"
    p.write_bytes(b"x")

    def deny(self, *a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "open", deny)
    with pytest.raises(SkyrouteError, match="permission denied"):
        read_image(p)


def test_empty_and_non_image(tmp_path):
    (tmp_path / "e.png").write_bytes(b"")
    with pytest.raises(SkyrouteError, match="empty"):
        read_image(tmp_path / "e.png")
    (tmp_path / "t.png").write_text("this is not an image\n" * 10)
    with pytest.raises(SkyrouteError, match="not an image"):
        read_image(tmp_path / "t.png")


@pytest.mark.parametrize("fmt", ["PNG", "JPEG"])
def test_truncated_file(tmp_path, fmt):
    rng = np.random.default_rng(1)
    arr = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format=fmt)
    data = buf.getvalue()
    p = tmp_path / f"a.{fmt.lower()}"
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(SkyrouteError, match="truncated or corrupt"):
        read_image(p)


def _png_claiming(width, height):
    """A tiny PNG whose header claims a huge size (a decompression bomb)."""
    import struct
    import zlib

    def chunk(kind, body):
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body)))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(b"\x00" * 100)) + chunk(b"IEND", b""))


@pytest.mark.parametrize("side", [5000, 100_000])
def test_huge_image_refused_before_decoding(side):
    data = _png_claiming(side, side)
    assert len(data) < 1000
    with pytest.raises(SkyrouteError, match="too large"):
        decode_image(data, name="bomb.png")


def test_limit_is_a_parameter():
    data = _png_bytes(np.zeros((40, 40, 3), np.uint8))
    assert decode_image(data).shape == (40, 40, 3)
    with pytest.raises(SkyrouteError, match="too large"):
        decode_image(data, max_pixels=1000)


def test_too_small():
    with pytest.raises(SkyrouteError, match="too small"):
        decode_image(_png_bytes(np.zeros((4, 40, 3), np.uint8)))


def test_check_image_array():
    ok = np.arange(20 * 40 * 3, dtype=np.uint8).reshape(20, 40, 3)
    checked = check_image_array(ok[:, ::2])  # a strided view comes back contiguous
    assert checked.flags.c_contiguous and np.array_equal(checked, ok[:, ::2])
    for bad, match in ((np.zeros((20, 20), np.uint8), r"shape \(H,W,3\), got \(20, 20\)"),
                       (np.zeros((20, 20, 3), np.float32), "must be uint8.*got dtype float32"),
                       (np.zeros((20, 20, 4), np.uint8), r"got \(20, 20, 4\)"),
                       (np.zeros((8, 20, 3), np.uint8), "too small: 20x8 pixels"),
                       ([[0, 0, 0]], "numpy array, got list")):
        with pytest.raises(SkyrouteError, match=match):
            check_image_array(bad)
    grey = np.full((20, 20), 7, np.uint8)
    assert np.array_equal(check_image_array(grey, any_channels=True), np.full((20, 20, 3), 7))
