"""bake/images.py: OpenImageIO round trips, channels, metadata, errors and atomic writes (no bpy)."""

import os

import numpy as np
import OpenImageIO as oiio
import pytest

from bumplab.bake import images
from bumplab.bake.images import (
    LUMA_WEIGHTS,
    ImageError,
    read_height,
    read_image,
    read_metadata,
    write_image,
    write_normal_map,
)

FORMATS = [("png", "8"), ("png", "16"), ("tif", "8"), ("tif", "16"), ("exr", "half"), ("exr", "float")]
# Largest round-trip error per depth: half a code for integers, half's precision for half.
TOLERANCE = {"8": 0.5 / 255 + 1e-6, "16": 0.5 / 65535 + 1e-7, "half": 1e-3, "float": 0.0}


def pixels(shape, seed=0):
    return np.random.default_rng(seed).random(shape).astype(np.float32)


@pytest.mark.parametrize("ext, depth", FORMATS)
@pytest.mark.parametrize("channels", [1, 3, 4])
def test_round_trip(tmp_path, ext, depth, channels):
    data = pixels((5, 7, channels))
    path = tmp_path / f"image.{ext}"
    write_image(path, data, depth=depth)
    back = read_image(path)
    assert back.shape == (5, 7, channels) and back.dtype == np.float32
    assert np.abs(back - data).max() <= TOLERANCE[depth]
    assert os.listdir(tmp_path) == [f"image.{ext}"]


@pytest.mark.parametrize("ext", ["png", "tif", "exr"])
def test_row_zero_is_the_top_of_the_file(tmp_path, ext):
    data = np.zeros((4, 3, 1), np.float32)
    data[0, 2] = 1.0  # top right
    path = tmp_path / f"corner.{ext}"
    write_image(path, data, depth="16" if ext != "exr" else "float")
    buf = oiio.ImageBuf(str(path))
    assert buf.getpixel(2, 0)[0] == pytest.approx(1.0)  # OIIO: x=2, y=0 is the top row
    assert buf.getpixel(0, 3)[0] == pytest.approx(0.0)
    assert read_image(path)[0, 2, 0] == pytest.approx(1.0)


def test_one_channel_image_is_not_transposed(tmp_path):
    # Regression: OIIO 3.0 misreads 2-D arrays for one-channel writes; we always pass (H, W, C).
    data = np.arange(15, dtype=np.float32).reshape(3, 5) / 15
    path = tmp_path / "gray.exr"
    write_image(path, data, depth="float")
    np.testing.assert_array_equal(read_image(path)[:, :, 0], data)


def test_integer_depths_round_and_clip(tmp_path):
    codes = np.array([[-0.2, 1.3, 10.49 / 255, 10.51 / 255, np.nan]], np.float32)[:, :, None]
    path = tmp_path / "q.png"
    write_image(path, codes, depth="8")
    back = read_image(path)[0, :, 0] * 255
    np.testing.assert_allclose(back, [0, 255, 10, 11, 0], atol=1e-4)


def test_float_depths_store_values_raw(tmp_path):
    data = np.array([[-3.5, 0.25, 1e5]], np.float32)[:, :, None]
    path = tmp_path / "raw.exr"
    write_image(path, data, depth="float")
    np.testing.assert_array_equal(read_image(path), data)


def test_height_of_rgb_is_rec709_luminance(tmp_path):
    data = np.zeros((1, 4, 3), np.float32)
    data[0, 0] = (1, 0, 0)
    data[0, 1] = (0, 1, 0)
    data[0, 2] = (0, 0, 1)
    data[0, 3] = (0.5, 0.5, 0.5)
    path = tmp_path / "rgb.exr"
    write_image(path, data, depth="float")
    height = read_height(path)
    assert height.shape == (1, 4)
    np.testing.assert_allclose(height[0], [*LUMA_WEIGHTS, 0.5], rtol=1e-6)


def test_height_of_rgba_ignores_alpha(tmp_path):
    data = np.zeros((2, 2, 4), np.float32)
    data[..., :3] = 0.5
    data[..., 3] = 0.1  # a low alpha must not darken the height (no premultiplication)
    path = tmp_path / "rgba.png"
    write_image(path, data, depth="16")
    np.testing.assert_allclose(read_height(path), 0.5, atol=1e-4)


def test_height_of_one_channel_is_that_channel(tmp_path):
    data = pixels((6, 4, 1))
    path = tmp_path / "h.tif"
    write_image(path, data, depth="16")
    np.testing.assert_allclose(read_height(path), data[:, :, 0], atol=TOLERANCE["16"])


def test_named_channel(tmp_path):
    data = pixels((3, 3, 4), seed=2)
    path = tmp_path / "c.exr"
    write_image(path, data, depth="float")
    np.testing.assert_array_equal(read_height(path, channel="G"), data[:, :, 1])
    np.testing.assert_array_equal(read_image(path, channel="a")[:, :, 0], data[:, :, 3])


def test_missing_channel_names_the_file_and_the_channels(tmp_path):
    path = tmp_path / "c.png"
    write_image(path, pixels((2, 2, 3)), depth="8")
    with pytest.raises(ImageError) as info:
        read_height(path, channel="Z")
    message = str(info.value)
    assert str(path) in message and "'Z'" in message and "R, G, B" in message


def test_missing_file(tmp_path):
    path = tmp_path / "nope.png"
    with pytest.raises(ImageError, match="no such file") as info:
        read_image(path)
    assert info.value.path == str(path)


@pytest.mark.parametrize("content", [b"", b"\x89PNG\r\n\x1a\n" + b"garbage" * 30, b"not an image at all"])
def test_corrupt_file_names_it(tmp_path, content):
    path = tmp_path / "broken.png"
    path.write_bytes(content)
    with pytest.raises(ImageError) as info:
        read_height(path)
    assert str(path) in str(info.value)
    assert isinstance(info.value, OSError)


def test_truncated_file_names_it(tmp_path):
    good = tmp_path / "good.exr"
    write_image(good, pixels((64, 64, 3)), depth="float")
    path = tmp_path / "truncated.exr"
    path.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ImageError) as info:
        read_image(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("ext, depth", FORMATS)
def test_metadata_round_trip(tmp_path, ext, depth):
    params = {"filter": "sobel", "scale": 0.02, "texel_size": [0.001, 0.002], "convention": "OPENGL"}
    path = tmp_path / f"meta.{ext}"
    write_image(path, pixels((2, 2, 3)), depth=depth, metadata=params)
    assert read_metadata(path) == params


def test_metadata_is_one_json_attribute(tmp_path):
    path = tmp_path / "meta.png"
    write_image(path, pixels((2, 2, 3)), metadata={"filter": np.str_("central"), "scale": np.float32(0.5)})
    spec = oiio.ImageInput.open(str(path)).spec()
    assert spec.getattribute(images.METADATA_KEY) == '{"filter": "central", "scale": 0.5}'


def test_no_metadata_reads_empty(tmp_path):
    path = tmp_path / "plain.png"
    write_image(path, pixels((2, 2, 3)))
    assert read_metadata(path) == {}


def test_unsupported_depth(tmp_path):
    with pytest.raises(ImageError, match="unsupported depth '12'"):
        write_image(tmp_path / "x.png", pixels((2, 2, 3)), depth="12")
    assert os.listdir(tmp_path) == []


def test_unknown_format_leaves_nothing(tmp_path):
    with pytest.raises(ImageError, match="no image writer"):
        write_image(tmp_path / "x.notaformat", pixels((2, 2, 3)))
    assert os.listdir(tmp_path) == []


def test_missing_folder(tmp_path):
    with pytest.raises(ImageError, match="cannot create a file"):
        write_image(tmp_path / "missing" / "x.png", pixels((2, 2, 3)))


@pytest.mark.parametrize("error", [OSError("disk full"), KeyboardInterrupt()])
def test_failed_write_leaves_nothing_behind_and_keeps_the_old_file(tmp_path, monkeypatch, error):
    path = tmp_path / "out.png"
    write_image(path, np.zeros((2, 2, 3), np.float32))
    before = path.read_bytes()

    def failing_replace(src, dst):
        raise error

    monkeypatch.setattr(images.os, "replace", failing_replace)
    with pytest.raises((ImageError, KeyboardInterrupt)):
        write_image(path, np.ones((2, 2, 3), np.float32))
    assert os.listdir(tmp_path) == ["out.png"]
    assert path.read_bytes() == before


def test_failed_encode_leaves_nothing_behind(tmp_path, monkeypatch):
    class Broken:
        def __init__(self, real):
            self.real = real

        def open(self, *args):
            return self.real.open(*args)

        def write_image(self, data):
            return False

        def close(self):
            return self.real.close()

        def geterror(self):
            return "simulated encoder failure"

    real_create = oiio.ImageOutput.create
    monkeypatch.setattr(images.oiio.ImageOutput, "create", lambda p: Broken(real_create(p)))
    with pytest.raises(ImageError, match="simulated encoder failure"):
        write_image(tmp_path / "x.exr", pixels((2, 2, 3)), depth="half")
    assert os.listdir(tmp_path) == []


def test_normal_map_encoding(tmp_path):
    normals = np.zeros((1, 2, 3), np.float32)
    normals[0, 0] = (0, 0, 1)
    normals[0, 1] = (-1, 1, 0)
    png = tmp_path / "n.png"
    write_normal_map(png, normals, depth="8")
    codes = np.rint(read_image(png) * 255)
    np.testing.assert_array_equal(codes[0], [[128, 128, 255], [0, 255, 128]])
    exr = tmp_path / "n.exr"
    write_normal_map(exr, normals, depth="float")
    np.testing.assert_array_equal(read_image(exr), normals)
    # 8-bit cannot hold 0 exactly (code 128 decodes to 1/255): within one code step.
    np.testing.assert_allclose(images.decode_normals(read_image(png)), normals, atol=1.001 / 255)


def test_height_of_grey_alpha_is_the_grey(tmp_path):
    data = np.zeros((2, 3, 2), np.float32)
    data[..., 0] = 0.25
    data[..., 1] = 1.0
    path = tmp_path / "ya.png"
    write_image(path, data, depth="16")
    np.testing.assert_allclose(read_height(path), 0.25, atol=1e-4)


def test_height_of_a_lone_named_channel(tmp_path):
    # A depth-style EXR with one channel called Z is a height as it is.
    path = tmp_path / "depth.exr"
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(4, 2, 1, oiio.FLOAT)
    spec.channelnames = ("Z",)
    out.open(str(path), spec)
    data = pixels((2, 4, 1), seed=9)
    out.write_image(data)
    out.close()
    np.testing.assert_array_equal(read_height(path), data[:, :, 0])
    np.testing.assert_array_equal(read_height(path, channel="z"), data[:, :, 0])


def test_remove_temporaries_takes_only_an_interrupted_writes_leftovers(tmp_path):
    from bumplab.bake.images import remove_temporaries

    target = tmp_path / "rock_normal.png"
    leftover = tmp_path / ".rock_normal.0123456789ab.tmp.png"
    leftover.write_bytes(b"partial")
    others = [tmp_path / ".rock_normal.png", tmp_path / ".rock_normal.0123456789ab.tmp.exr",
              tmp_path / ".other_normal.0123456789ab.tmp.png", tmp_path / ".rock_normal.xyz.tmp.png"]
    for other in others:
        other.write_bytes(b"keep")
    assert remove_temporaries(target) == 1
    assert not leftover.exists() and all(other.exists() for other in others)
    assert remove_temporaries(tmp_path / "missing" / "x.png") == 0


def test_a_write_that_fails_after_creating_its_temporary_leaves_nothing(tmp_path, monkeypatch):
    import OpenImageIO as oiio

    class Failing:
        def __init__(self, inner):
            self.inner = inner

        def open(self, path, spec):
            return self.inner.open(path, spec)

        def write_image(self, data):
            raise KeyboardInterrupt  # as a signal would, mid-write

        def close(self):
            return self.inner.close()

        def geterror(self):
            return ""

    create = oiio.ImageOutput.create
    monkeypatch.setattr(oiio.ImageOutput, "create", lambda path: Failing(create(path)))
    with pytest.raises(KeyboardInterrupt):
        write_image(tmp_path / "n.png", np.zeros((4, 4, 3), np.float32))
    assert list(tmp_path.iterdir()) == []


# --- hostile files: one-line refusals, never a hang, never a silent conversion ----------------------------

def _cmyk_tiff(path, inks):
    """A CMYK TIFF (photometric "separated") holding ``inks`` (H, W, 4) uint8 as C, M, Y, K."""
    spec = oiio.ImageSpec(inks.shape[1], inks.shape[0], 4, oiio.UINT8)
    spec.channelnames = ("C", "M", "Y", "K")
    spec.attribute("tiff:ColorSpace", "CMYK")
    spec.attribute("oiio:RawColor", 1)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(inks) and out.close()


def test_a_cmyk_tiff_is_not_converted_silently(tmp_path):
    # It was: OIIO turned the inks into RGB, so the "height" was an inverted K.
    inks = np.random.default_rng(2).integers(0, 256, (6, 5, 4)).astype(np.uint8)
    path = tmp_path / "cmyk.tif"
    _cmyk_tiff(path, inks)
    with pytest.raises(ImageError, match=r"a CMYK image has no grey height: name the channel that holds it "
                                         r"\(C, M, Y, K\)"):
        read_height(path)
    for k, ink in enumerate("CMYK"):  # the codes as stored, / 255 (OIIO's float division: within 1 ulp)
        np.testing.assert_allclose(read_height(path, channel=ink), inks[..., k] / 255.0, rtol=1e-7, atol=0)
    np.testing.assert_allclose(read_image(path), inks / 255.0, rtol=1e-7, atol=0)


def test_a_truncated_png_is_one_line_and_libpng_prints_nothing(tmp_path, capfd):
    path = tmp_path / "h.png"
    write_image(path, pixels((64, 64, 1)), depth="16")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    capfd.readouterr()
    with pytest.raises(ImageError) as info:
        read_height(path)
    # It was three lines from OIIO, after libpng's own "libpng error: ..." on stderr.
    assert str(info.value) == f"{path}: truncated PNG (the file ends inside its IDAT chunk)"
    assert capfd.readouterr().err == ""


def test_a_png_with_a_damaged_chunk_is_refused_in_one_line(tmp_path, capfd):
    path = tmp_path / "h.png"
    write_image(path, pixels((64, 64, 1)), depth="16")
    data = bytearray(path.read_bytes())
    start = data.find(b"IDAT") + 30
    data[start:start + 8] = bytes(b ^ 0x5A for b in data[start:start + 8])
    path.write_bytes(bytes(data))
    capfd.readouterr()
    with pytest.raises(ImageError, match=r"corrupt PNG \(its IDAT chunk fails its CRC check\)$"):
        read_height(path)
    assert capfd.readouterr().err == ""


def test_a_truncated_tiff_is_refused_not_read_as_zeros(tmp_path):
    # libtiff returned the missing strips as zeros with only a pending error; the height had a flat hole.
    path = tmp_path / "h.tif"
    write_image(path, pixels((64, 64, 1)), depth="16")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ImageError, match="corrupt or truncated image") as info:
        read_height(path)
    assert "\n" not in str(info.value)


def test_every_image_error_is_one_line():
    error = ImageError("x.png", "Read error: end of file\nPNG read error: IDAT: end of file\n\nPNG library error\n"
                                "PNG read error: IDAT: end of file")
    assert error.reason == "Read error: end of file; PNG read error: IDAT: end of file; PNG library error"
    assert str(error) == f"x.png: {error.reason}"


@pytest.mark.parametrize("kind", ["fifo", "device", "folder"])
def test_only_regular_files_are_read(tmp_path, kind):
    # A FIFO blocked the read until a writer came (forever); /dev/zero never ends.
    if kind == "fifo":
        path = tmp_path / "h.png"
        os.mkfifo(path)
        reason = "not a regular file (a FIFO); only files are read"
    elif kind == "device":
        path = "/dev/zero"
        reason = "not a regular file (a device or socket); only files are read"
    else:
        path = tmp_path / "h.png"
        path.mkdir()
        reason = "not a regular file (a folder); only files are read"
    for read in (read_height, read_image, read_metadata):
        with pytest.raises(ImageError) as info:
            read(path)
        assert info.value.reason == reason
    with pytest.raises(ImageError) as info:
        images.open_regular_file(path)
    assert info.value.reason == reason


def test_stale_temporaries_only_ours_and_only_stale_are_removed(tmp_path):
    from bumplab.bake.images import STALE_SECONDS, remove_stale_temporaries

    old = os.path.getmtime(tmp_path) - STALE_SECONDS - 5

    def make(name, age=old, content=b"partial"):
        path = tmp_path / name
        path.write_bytes(content)
        os.utime(path, (age, age))
        return path

    ours = [make(".rock_normal.0123456789ab.tmp.png"), make(".a.b.c.fedcba987654.tmp.EXR"),
            make(".x.00000000000a.tmp.tif"), make(".y.00000000000b.tmp.tiff")]
    kept = [make(".rock_normal.0123456789ab.tmp.png.bak"),  # not our pattern from here on
            make("rock_normal.0123456789ab.tmp.png"), make(".rock_normal.0123456789AB.tmp.png"),
            make(".rock_normal.0123456789a.tmp.png"), make(".rock_normal.0123456789ab.tmp.jpg"),
            make(".notes.tmp.png"), make(".rock_normal.png"), make("rock_normal.png"),
            make(".fresh.0123456789ab.tmp.png", age=os.path.getmtime(tmp_path))]  # a live write's: fresh
    (tmp_path / ".dir.0123456789ab.tmp.png").mkdir()  # not a file
    os.utime(tmp_path / ".dir.0123456789ab.tmp.png", (old, old))
    os.symlink(ours[0].name, tmp_path / ".link.0123456789ab.tmp.png")
    os.utime(tmp_path / ".link.0123456789ab.tmp.png", (old, old), follow_symlinks=False)
    deeper = tmp_path / "sub"
    deeper.mkdir()
    below = deeper / ".rock_normal.0123456789ab.tmp.png"
    below.write_bytes(b"partial")
    os.utime(below, (old, old))

    assert remove_stale_temporaries(tmp_path) == 4
    assert not any(path.exists() for path in ours)
    assert all(path.exists() for path in kept) and below.exists()
    assert (tmp_path / ".dir.0123456789ab.tmp.png").is_dir()
    assert os.path.islink(tmp_path / ".link.0123456789ab.tmp.png")
    assert remove_stale_temporaries(tmp_path / "missing") == 0
