"""Image IO for bakes, through OpenImageIO (no bpy).

Contract
--------
* Arrays are float32, shaped ``(H, W, C)``; row 0 is the top of the image, as
  OpenImageIO reads it (no flip, unlike ``bpy.types.Image.pixels``).
* Reading: 8/16-bit integer files (PNG, TIFF, ...) are normalised to 0..1
  (value / 255 or / 65535); half/float files (EXR) are returned raw. Values are
  *data*: no colour-space decoding is applied, an 8-bit sRGB-tagged height PNG
  gives code / 255. Alpha stays unassociated (no premultiplication on read).
* Height: a named channel (``channel="R"``, ``"Z"``, ...); else, by channel
  names, the luminance of R, G, B with the Rec. 709 / sRGB weights
  ``LUMA_WEIGHTS`` (applied to the stored values, no linearisation), else the
  ``Y`` channel, else the first channel (a one-channel file as is).
* Writing: ``depth`` is ``'8'``, ``'16'`` (values clipped to 0..1, then
  rounded to the nearest code), ``'half'`` or ``'float'`` (raw; any case). The write is
  atomic: a temporary file in the destination's folder, then ``os.replace``;
  on any error the temporary file is removed and the destination untouched.
* Metadata: a ``dict`` of JSON-serialisable values, stored as one JSON string
  attribute ``"bumplab:params"`` (``METADATA_KEY``). PNG keeps it as a tEXt
  chunk and EXR as a string header attribute under that name; TIFF has no
  free-form tags, so there it goes into ``ImageDescription`` prefixed
  ``"bumplab:params "``. ``read_metadata`` reads it back from any of these.
* Only regular files are read (a folder, device or FIFO is refused, never opened: ``/dev/zero``
  would never end). A PNG's chunks are checked (lengths, and the CRCs of the critical chunks)
  before it is decoded, so a truncated or damaged PNG is refused in our words before libpng
  would print its own. A CMYK image (TIFF, JPEG) is read as stored, channels ``C``, ``M``,
  ``Y``, ``K`` (never converted to RGB); its height must be named (``channel="K"``): there
  is no luminance of ink.
* Temporaries: ``.{stem}.{12 hex digits}.tmp{ext}`` beside the destination. One left by a
  killed process is removed by ``remove_stale_temporaries`` once it has not changed for
  ``STALE_SECONDS``; nothing else is ever removed.
* Every failure raises ``ImageError`` naming the file and the reason, in one line.
"""

import json
import os
import re
import secrets
import stat
import struct
import time
import zlib

import numpy as np
import OpenImageIO as oiio

from . import options
from ..errors import BumpLabError

METADATA_KEY = "bumplab:params"
# Rec. 709 / sRGB primaries' luminance weights.
LUMA_WEIGHTS = (0.2126, 0.7152, 0.0722)
DEPTHS = options.DEPTH.choices
# A write refreshes its temporary's modification time as it goes (every few milliseconds); ten minutes
# without a change means its writer is gone, even for a writer on another machine sharing the folder.
STALE_SECONDS = 600

# Names, not OIIO objects: module-level nanobind objects outlive OIIO at exit ("leaked").
_OIIO_FORMATS = {"8": "UINT8", "16": "UINT16", "half": "HALF", "float": "FLOAT"}
_INT_CODES = {"8": (np.uint8, 255.0), "16": (np.uint16, 65535.0)}
_DEFAULT_CHANNEL_NAMES = {
    1: ("Y",),
    2: ("Y", "A"),
    3: ("R", "G", "B"),
    4: ("R", "G", "B", "A"),
}
# Formats whose writers drop arbitrary attributes; their description tag carries the JSON instead.
_DESCRIPTION_ONLY_EXTENSIONS = (".tif", ".tiff")


class ImageError(BumpLabError, OSError):
    """An image could not be read or written; ``path`` and ``reason`` say which and why."""

    def __init__(self, path, reason):
        self.path = os.fspath(path)
        self.reason = one_line(reason)
        super().__init__(f"{self.path}: {self.reason}")


def one_line(text):
    """``text`` (e.g. a library's multi-line error) as one line: its distinct lines joined by "; "."""
    lines = (line.strip() for line in str(text).splitlines())
    return "; ".join(dict.fromkeys(line for line in lines if line))


def check_regular_file(path):
    """Raise ``ImageError`` unless ``path`` is a regular file (after symbolic links)."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise _cannot_read(path, exc) from None
    _require_regular(path, mode)


def open_regular_file(path):
    """``path`` opened for binary reading, if it is a regular file; else ``ImageError``. Never blocks
    (a FIFO is opened without waiting for a writer, then refused) and never reads a device."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except OSError as exc:
        raise _cannot_read(path, exc) from None
    try:
        _require_regular(path, os.fstat(fd).st_mode)
    except BaseException:
        os.close(fd)
        raise
    return os.fdopen(fd, "rb")


def _require_regular(path, mode):
    if not stat.S_ISREG(mode):
        kind = "a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "a device or socket"
        raise ImageError(path, f"not a regular file ({kind}); only files are read")


def _cannot_read(path, exc):
    if isinstance(exc, FileNotFoundError):
        return ImageError(path, "no such file")
    if isinstance(exc, IsADirectoryError):
        return ImageError(path, "not a regular file (a folder); only files are read")
    return ImageError(path, f"cannot read ({exc.strerror or exc})")


def _open_input(path, raw_color=False):
    path = os.fspath(path)
    check_regular_file(path)
    config = oiio.ImageSpec()
    # Keep RGBA as stored; a height or normal in RGB must not be multiplied by alpha.
    config.attribute("oiio:UnassociatedAlpha", 1)
    if raw_color:
        config.attribute("oiio:RawColor", 1)
    inp = oiio.ImageInput.open(path, config)
    if inp is None:
        reason = oiio.geterror() or "unreadable or unsupported image"
        raise ImageError(path, f"cannot open image ({reason.strip()})")
    return inp


def _is_cmyk(spec):
    if spec.getattribute("tiff:PhotometricInterpretation") == 5:  # "separated": ink channels
        return True
    return any(spec.getattribute(key) == "CMYK" for key in ("tiff:ColorSpace", "jpeg:ColorSpace"))


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _check_png(path):
    """Walk a PNG's chunks: every length inside the file, critical chunks' CRCs right, IEND reached."""
    with open_regular_file(path) as f:
        if f.read(8) != _PNG_SIGNATURE:
            return
        while True:
            header = f.read(8)
            if len(header) < 8:
                raise ImageError(path, "truncated PNG (the file ends before its IEND chunk)")
            length, kind = struct.unpack(">I4s", header)
            name = kind.decode("latin-1")
            crc = zlib.crc32(kind)
            left = length
            while left:
                block = f.read(min(left, 1 << 20))
                if not block:
                    raise ImageError(path, f"truncated PNG (the file ends inside its {name} chunk)")
                crc = zlib.crc32(block, crc)
                left -= len(block)
            stored = f.read(4)
            if len(stored) < 4:
                raise ImageError(path, f"truncated PNG (the file ends inside its {name} chunk)")
            # Critical chunks (upper-case first letter) must be intact; libpng only warns about others.
            if kind[:1].isupper() and struct.unpack(">I", stored)[0] != crc:
                raise ImageError(path, f"corrupt PNG (its {name} chunk fails its CRC check)")
            if kind == b"IEND":
                return


def read_image(path, channel=None):
    """Read an image as float32 ``(H, W, C)``, row 0 at the top.

    ``channel``: a channel name (e.g. ``"R"``, ``"Y"``, ``"Z"``; exact, else
    case-insensitive); when given the result is ``(H, W, 1)`` of that channel.
    Integer files are normalised to 0..1, float files returned raw; CMYK files as their
    four ink channels. Raises ``ImageError``.
    """
    return _read(path, channel)[0]


def _read(path, channel):
    """(pixels (H, W, C) float32, channel names, whether the channels are CMYK inks)."""
    path = os.fspath(path)
    _check_png(path)  # which refuses what is not a regular file, before OIIO could block on a FIFO
    inp = _open_input(path)
    cmyk = _is_cmyk(inp.spec())
    if cmyk:  # opened again as stored: OIIO would otherwise convert the inks to RGB
        inp.close()
        inp = _open_input(path, raw_color=True)
    try:
        spec = inp.spec()
        names = tuple(spec.channelnames)
        if channel is not None:
            index = _channel_index(path, names, channel)
            pixels = inp.read_image(0, 0, index, index + 1, oiio.FLOAT)
            names = (names[index],)
        else:
            pixels = inp.read_image(oiio.FLOAT)
        # A reader may return pixels and an error: libtiff fills the strips of a truncated TIFF with zeros.
        error = inp.geterror()
        if pixels is None or error:
            reason = error or oiio.geterror() or "read failed"
            raise ImageError(path, f"corrupt or truncated image ({reason})")
        pixels = pixels.reshape(spec.height, spec.width, len(names))
        return np.ascontiguousarray(pixels, dtype=np.float32), names, cmyk
    finally:
        inp.close()


def _channel_index(path, names, channel):
    if channel in names:
        return names.index(channel)
    lowered = [n.lower() for n in names]
    if channel.lower() in lowered:
        return lowered.index(channel.lower())
    raise ImageError(
        path, f"no channel named {channel!r} (channels: {', '.join(names) or 'none'})"
    )


def read_height(path, channel=None):
    """Read a height map as float32 ``(H, W)``, row 0 at the top.

    With ``channel``, that named channel. Otherwise by the file's channel names:
    R, G, B present -> their luminance with ``LUMA_WEIGHTS`` (alpha ignored); else
    a ``Y`` (grey) channel; else the first channel (e.g. a lone ``Z``). A CMYK file
    needs ``channel`` (its ``Y`` is yellow ink). Raises ``ImageError``.
    """
    pixels, names, cmyk = _read(path, channel)
    if channel is None and cmyk:
        raise ImageError(path, f"a CMYK image has no grey height: name the channel that holds it "
                               f"({', '.join(names)})")
    if channel is None and {"R", "G", "B"} <= set(names):
        r, g, b = (pixels[:, :, names.index(n)] for n in "RGB")
        wr, wg, wb = (np.float32(w) for w in LUMA_WEIGHTS)
        height = r * wr
        height += g * wg
        height += b * wb
        return height
    index = names.index("Y") if channel is None and "Y" in names else 0
    return pixels[:, :, index].copy()


def read_metadata(path):
    """Return the ``dict`` that ``write_image`` stored in ``path`` (empty when none)."""
    inp = _open_input(path)
    try:
        spec = inp.spec()
        text = spec.getattribute(METADATA_KEY)
        if text is None:
            description = spec.getattribute("ImageDescription") or ""
            prefix = METADATA_KEY + " "
            if isinstance(description, str) and description.startswith(prefix):
                text = description[len(prefix):]
    finally:
        inp.close()
    if not text:
        return {}
    try:
        return json.loads(text)
    except ValueError as exc:
        raise ImageError(path, f"unreadable {METADATA_KEY} metadata ({exc})") from exc


def write_image(path, pixels, depth="8", metadata=None):
    """Write float ``(H, W, C)`` (or ``(H, W)``) pixels to ``path`` atomically.

    The format follows the extension. ``depth`` '8'/'16' clip to 0..1 and round
    to the nearest code; 'half'/'float' store the values raw. ``metadata`` is a
    JSON-serialisable ``dict`` stored under ``METADATA_KEY``. Raises ``ImageError``.
    """
    path = os.fspath(path)
    depth = str(depth).lower()
    if depth not in DEPTHS:
        raise ImageError(path, f"unsupported depth {depth!r} (use one of {', '.join(DEPTHS)})")
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        # OIIO 3.0 misreads a 2-D array for a one-channel image; always hand it (H, W, C).
        pixels = pixels[:, :, None]
    if pixels.ndim != 3 or 0 in pixels.shape:
        raise ImageError(path, f"pixels must be (H, W, C) with no empty axis, got {pixels.shape}")
    height, width, nchannels = pixels.shape
    data = _encode(pixels, depth)

    folder, name = os.path.split(os.path.abspath(path))
    stem, ext = os.path.splitext(name)
    if not ext:
        raise ImageError(path, "no file extension to choose the image format from")
    out = oiio.ImageOutput.create(path)
    if out is None:
        raise ImageError(path, f"no image writer for {ext!r} ({oiio.geterror().strip()})")

    spec = oiio.ImageSpec(width, height, nchannels, getattr(oiio, _OIIO_FORMATS[depth]))
    spec.channelnames = _DEFAULT_CHANNEL_NAMES.get(
        nchannels, tuple(f"channel{i}" for i in range(nchannels))
    )
    if nchannels in (2, 4):
        spec.attribute("oiio:UnassociatedAlpha", 1)
    if metadata:
        text = json.dumps(metadata, sort_keys=True, default=_json_default)
        if ext.lower() in _DESCRIPTION_ONLY_EXTENSIONS:
            spec.attribute("ImageDescription", f"{METADATA_KEY} {text}")
        else:
            spec.attribute(METADATA_KEY, text)

    # The temporary keeps the extension so tools that sniff it see the right format.
    # The name is chosen before anything exists, so an interrupt at any point finds what it must remove.
    tmp_path = os.path.join(folder, f"{_temporary_prefix(name)}{secrets.token_hex(6)}.tmp{ext}")
    try:
        try:
            # 0o666 and the umask: the output gets the modes any new file would (mkstemp's are 0o600).
            fd = os.open(tmp_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except OSError as exc:
            if isinstance(exc, FileExistsError):
                tmp_path = None  # another writer's file: not ours to remove
            raise ImageError(path, f"cannot create a file in {folder} ({exc.strerror or exc})") from exc
        os.close(fd)
        if not out.open(tmp_path, spec):
            raise ImageError(path, f"cannot write image ({out.geterror().strip()})")
        ok = out.write_image(data)
        closed = out.close()
        if not ok or not closed:
            raise ImageError(path, f"cannot write image ({out.geterror().strip()})")
        try:
            os.replace(tmp_path, path)
        except OSError as exc:
            raise ImageError(path, f"cannot replace the file ({exc.strerror or exc})") from exc
    except BaseException:
        try:
            out.close()
        except Exception:
            pass
        # The traceback keeps this frame alive; do not let it keep the OIIO objects too.
        out = spec = None
        if tmp_path is not None and os.path.exists(tmp_path):
            os.unlink(tmp_path)
        raise


def _temporary_prefix(name):
    return f".{os.path.splitext(name)[0]}."


def remove_temporaries(path):
    """Remove what an interrupted `write_image` of ``path`` may have left (its hidden temporaries);
    only safe once no process is writing ``path`` any more. Returns how many were removed."""
    folder, name = os.path.split(os.path.abspath(os.fspath(path)))
    prefix, suffix = _temporary_prefix(name), ".tmp" + os.path.splitext(name)[1]
    removed = 0
    try:
        entries = os.listdir(folder)
    except OSError:
        return 0
    for entry in entries:
        middle = entry[len(prefix):-len(suffix)] if entry.startswith(prefix) and entry.endswith(suffix) else ""
        if len(middle) == 12 and all(c in "0123456789abcdef" for c in middle):
            try:
                os.unlink(os.path.join(folder, entry))
                removed += 1
            except FileNotFoundError:
                pass
    return removed


# `write_image`'s temporaries, for the formats BumpLab writes: ".<stem>.<12 hex digits>.tmp<ext>".
_TEMPORARY = re.compile(r"\..*\.[0-9a-f]{12}\.tmp\.(?i:png|tiff?|exr)")


def remove_stale_temporaries(folder, older_than=STALE_SECONDS):
    """Remove from ``folder`` (not below it) what killed writers left: regular files named as
    `write_image` names its temporaries, unchanged for ``older_than`` seconds. A live write keeps
    its temporary fresh, and a write whose temporary is gone fails cleanly at its rename, so this
    never costs a finished file. Returns how many were removed."""
    limit = time.time() - older_than
    removed = 0
    try:
        entries = os.scandir(folder)
    except OSError:
        return 0
    with entries:
        for entry in entries:
            if not _TEMPORARY.fullmatch(entry.name):
                continue
            try:
                info = entry.stat(follow_symlinks=False)
                if stat.S_ISREG(info.st_mode) and info.st_mtime < limit:
                    os.unlink(entry.path)
                    removed += 1
            except OSError:
                pass  # gone already (its writer finished, another run swept it) or not ours to remove
    return removed


def _json_default(value):
    # numpy scalars and arrays from the bake parameters.
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


def _encode(pixels, depth):
    if depth in _INT_CODES:
        dtype, top = _INT_CODES[depth]
        scaled = np.clip(pixels.astype(np.float32, copy=False), 0.0, 1.0) * np.float32(top)
        # NaN survives clip; write it as 0 rather than an undefined integer cast.
        np.nan_to_num(scaled, copy=False, nan=0.0)
        return np.rint(scaled, out=scaled).astype(dtype)
    return np.ascontiguousarray(pixels, dtype=np.float32)


def encode_normals(normals):
    """Map unit normals in [-1, 1] to colour 0..1 (``n * 0.5 + 0.5``) for integer files."""
    colour = np.multiply(normals, np.float32(0.5), dtype=np.float32)
    colour += np.float32(0.5)
    return colour


def decode_normals(colour):
    """Inverse of ``encode_normals``: colour 0..1 back to [-1, 1]."""
    normals = np.multiply(colour, np.float32(2.0), dtype=np.float32)
    normals -= np.float32(1.0)
    return normals


def write_normal_map(path, normals, depth="8", metadata=None):
    """Write ``(H, W, 3)`` unit normals: 8/16-bit as ``n * 0.5 + 0.5``, half/float raw."""
    depth = str(depth).lower()
    pixels = encode_normals(normals) if depth in _INT_CODES else normals
    write_image(path, pixels, depth=depth, metadata=metadata)
