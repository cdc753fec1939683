"""Image loading: conversions and the one-line errors for bad files."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from invisible.data.images import (
    ImageError,
    fit_size,
    list_images,
    load_image,
    parse_size,
    resize,
    save_image,
)


def test_rgb_grey_rgba_palette(tmp_path):
    rgb = np.zeros((20, 30, 3), np.uint8)
    rgb[..., 0] = 200
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    x = load_image(tmp_path / "rgb.png")
    assert x.shape == (3, 20, 30) and x.dtype == torch.float32 and x[0].max() == 200 and x[1].max() == 0
    u8 = load_image(tmp_path / "rgb.png", dtype=torch.uint8)  # 8-bit storage for in-memory datasets
    assert u8.dtype == torch.uint8 and torch.equal(u8.float(), x)

    Image.fromarray(np.full((20, 30), 77, np.uint8), mode="L").save(tmp_path / "grey.png")
    g = load_image(tmp_path / "grey.png")
    assert g.shape == (3, 20, 30) and torch.all(g == 77)

    rgba = np.zeros((20, 30, 4), np.uint8)
    rgba[..., 2] = 255
    rgba[:, :15, 3] = 255  # left half opaque blue, right half transparent -> white
    Image.fromarray(rgba, mode="RGBA").save(tmp_path / "rgba.png")
    a = load_image(tmp_path / "rgba.png")
    assert torch.equal(a[:, 0, 0], torch.tensor([0.0, 0.0, 255.0]))
    assert torch.equal(a[:, 0, 29], torch.tensor([255.0, 255.0, 255.0]))

    Image.fromarray(rgb).convert("P").save(tmp_path / "pal.png")
    assert load_image(tmp_path / "pal.png").shape == (3, 20, 30)


def test_bad_files(tmp_path):
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(ImageError, match="empty.png: the file is empty"):
        load_image(tmp_path / "empty.png")
    (tmp_path / "text.jpg").write_text("hello")
    with pytest.raises(ImageError, match="text.jpg: not a readable image"):
        load_image(tmp_path / "text.jpg")
    Image.fromarray(np.zeros((64, 64, 3), np.uint8)).save(tmp_path / "cut.png")
    data = (tmp_path / "cut.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(ImageError, match="cut.png: not a readable image"):
        load_image(tmp_path / "cut.png")
    with pytest.raises(ImageError, match="nope.png: no such image file"):
        load_image(tmp_path / "nope.png")
    Image.fromarray(np.zeros((40, 40, 3), np.uint8)).save(tmp_path / "big.png")
    with pytest.raises(ImageError, match="big.png: 40x40 .* above the limit .* --max-pixels"):
        load_image(tmp_path / "big.png", max_pixels=1000)


def test_folder_size_and_resize(tmp_path):
    with pytest.raises(ImageError, match="holds no images"):
        list_images(tmp_path)
    save_image(torch.full((3, 8, 8), 128.0), tmp_path / "b.png")
    save_image(torch.zeros(3, 8, 8), tmp_path / "a.jpg")
    assert [p.name for p in list_images(tmp_path)] == ["a.jpg", "b.png"]
    assert not list(tmp_path.glob("*.tmp*"))
    assert parse_size("368x432") == (368, 432)
    with pytest.raises(ImageError, match="HEIGHTxWIDTH"):
        parse_size("big")
    with pytest.raises(ImageError, match="16..8192"):
        parse_size("4x4")
    assert fit_size(512, 1024, (368, 432), keep_aspect=True) == (216, 432)
    assert fit_size(512, 1024, (368, 432), keep_aspect=False) == (368, 432)
    assert resize(torch.ones(1, 3, 40, 50) * 9, (20, 25)).shape == (1, 3, 20, 25)
    assert torch.allclose(resize(torch.ones(3, 40, 50) * 9, (20, 25)), torch.full((3, 20, 25), 9.0))
