"""Batch bakes: planning, up-to-date checks and fault-isolated, interruptible parallel runs (no bpy).

Contract
--------
* An *item* is a plain dict ``{"source", "target", "options"}``; ``options`` holds every bake
  option (``OPTION_KEYS``) in canonical form (``canonical_options``). Items are picklable, so
  they go to worker processes as they are.
* ``plan(inputs, output, defaults, names=..., patterns=...)`` expands files, folders (searched
  recursively, sorted; hidden files and files inside the output folder ignored; ``patterns``
  are ``fnmatch`` globs on the file name, or on the relative path when they hold a ``/``) and
  job files (``.toml`` / ``.json``, see ``read_job_file``) into items. A folder's files keep
  their relative layout under the output folder. Names come from a pattern such as
  ``{stem}_normal{ext}`` (fields: ``stem``, ``name`` = the source's file name, ``ext`` =
  ``.png`` for 8/16-bit, ``.exr`` for half/float; nothing else, see ``options.NAME``), and every
  target is inside its output folder. Bad arguments raise ``BatchError`` before anything is
  written: an option outside its ``bake.options`` range, and any plan that would write one of
  its own inputs (files compared by identity, ``file_identity``: a source named through a
  symbolic or hard link, or another item's output) or put an output under a file or in a folder
  that cannot be written.
* Up to date: every written map carries, under ``"inputs"`` in its ``bumplab:params``
  metadata, ``record(item, digest)`` = the SHA-256 of the source file's bytes, every option
  and ``FORMAT_VERSION``. ``bake_item`` skips an item whose target holds an equal record,
  unless ``force``. The metadata holds no time or host, so a bake is reproducible byte for byte.
* ``take_slice(items, k, n)`` keeps slice K of N (``parse_slice("K/N")``, 1-based) of a plan,
  the same on every machine: how a render farm splits one batch over workers.
* ``bake_item`` never raises for a bad input: it returns a result dict ``{"source",
  "target", "status": "baked" | "skipped" | "failed", "reason", "size", "texel_size", "seconds"}``.
* ``run(items, jobs, ...)`` bakes in-process for ``jobs == 1`` and otherwise in ``jobs``
  worker processes (``bake.pool``: workers import this module, never bpy; up-to-date items are
  found in the parent first). SIGTERM in the parent becomes ``KeyboardInterrupt``; on an
  interrupt no further item is handed out and every worker is stopped inside its current write
  (so ``write_image`` removes its temporary file). Nothing partial is left; a re-run skips what
  was finished and bakes the rest. A worker that dies fails only its item. What a kill -9 left
  (stale temporaries, ``images.remove_stale_temporaries``) goes from the folders ``run`` writes.
"""

import fnmatch
import functools
import hashlib
import json
import os
import re
import signal
import time
import unicodedata

from . import options, pool
from ..errors import BumpLabError
from .images import (DEPTHS, ImageError, open_regular_file, read_height, read_metadata, remove_stale_temporaries,
                     remove_temporaries, write_normal_map)
from .normals import NormalMapError, height_to_normal

FORMAT_VERSION = 1
DEFAULT_NAME = options.NAME.default
IMAGE_EXTENSIONS = (".png", ".tif", ".tiff", ".exr")
JOB_EXTENSIONS = (".toml", ".json")
INTEGER_EXTENSIONS = (".png", ".tif", ".tiff")
FLOAT_EXTENSIONS = (".exr",)
CONVENTIONS = options.CONVENTION.choices  # as the command line spells them
OPTION_KEYS = tuple(option.key for option in options.MAP_OPTIONS)
DEFAULTS = {option.key: option.default for option in options.MAP_OPTIONS}
_JOB_TOP_KEYS = set(OPTION_KEYS) | {"name", "pattern", "output", "inputs"}
_JOB_INPUT_KEYS = set(OPTION_KEYS) | {"name", "pattern", "path"}


class BatchError(BumpLabError, ValueError):
    """Bad batch arguments or job file (exit status 2 on the command line)."""


# --- options -------------------------------------------------------------------------------------

def checked(option, value, where=None):
    """``option.check(value)`` (see `bake.options`), its refusal a ``BatchError``: prefixed by ``where`` (a job
    file entry), or, when ``where`` is None, with the option spelled as on the command line (``--scale``)."""
    try:
        return option.check(value)
    except options.OptionError as exc:
        raise BatchError(exc.describe(option.flag) if where is None else f"{where}: {exc}") from None


def canonical_options(given, where=None):
    """Validated options with every key of ``OPTION_KEYS`` (the rules of `bake.options`): filter and
    convention lower-case, scale a float, texel_size ``None`` or ``[sx, sy]``, wrap a bool, depth one
    of ``DEPTHS`` or ``None`` (chosen later from the name), channel ``None`` or a name. ``where``: the
    job file entry they come from; None for the command line."""
    unknown = set(given) - set(OPTION_KEYS)
    if unknown:
        raise BatchError(f"{where or 'options'}: unknown option(s) {', '.join(sorted(unknown))}")
    out = dict(DEFAULTS)
    out.update(given)
    for option in options.MAP_OPTIONS:
        if option is options.TEXEL_SIZE or (out[option.key] is None and option.default is None):
            continue
        out[option.key] = checked(option, out[option.key], where)
    texel = out["texel_size"]
    if texel is not None:
        texel = list(texel) if isinstance(texel, (list, tuple)) else [texel]
        if not 1 <= len(texel) <= 2:
            spelled = "--texel-size" if where is None else f"{where}: texel_size"
            raise BatchError(f"{spelled} takes one or two values (SX [SY]), got {len(texel)}")
        texel = [checked(options.TEXEL_SIZE, value, where) for value in texel]
        out["texel_size"] = [texel[0], texel[-1]]
    if out["filter"] == "spectral" and not out["wrap"]:
        raise BatchError(f"{where or 'command line'}: --filter spectral needs a tiling map; "
                         f"drop --no-wrap or choose another filter")
    return out


# --- planning ------------------------------------------------------------------------------------

def read_job_file(path):
    """A job file as a dict. TOML (``tomllib``) or JSON, by extension. Top level: any bake option
    (``filter``, ``scale``, ``texel_size``, ``convention``, ``wrap``, ``depth``, ``channel``), ``name``
    (output name pattern), ``pattern`` (glob or list of globs for folders), ``output`` (folder,
    relative to the job file; ``-o`` wins) and ``inputs``: a list of paths (relative to the job
    file) or of tables ``{path = "...", <any of the keys above but output>}`` overriding the top level."""
    try:
        with open_regular_file(path) as f:
            data = f.read()
    except ImageError as exc:
        raise BatchError(f"{path}: cannot read job file ({exc.reason})") from None
    try:
        if path.lower().endswith(".toml"):
            import tomllib

            job = tomllib.loads(data.decode("utf-8"))
        else:
            job = json.loads(data.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise BatchError(f"{path}: not a valid job file ({exc})") from None
    if not isinstance(job, dict):
        raise BatchError(f"{path}: a job file must hold a table/object at the top")
    unknown = set(job) - _JOB_TOP_KEYS
    if unknown:
        raise BatchError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}")
    inputs = job.get("inputs")
    if not isinstance(inputs, list) or not inputs:
        raise BatchError(f"{path}: 'inputs' must be a non-empty list")
    entries = []
    for k, entry in enumerate(inputs):
        if isinstance(entry, str):
            entry = {"path": entry}
        if not isinstance(entry, dict) or not isinstance(entry.get("path"), str):
            raise BatchError(f"{path}: inputs[{k}] must be a path or a table with 'path'")
        unknown = set(entry) - _JOB_INPUT_KEYS
        if unknown:
            raise BatchError(f"{path}: inputs[{k}]: unknown key(s) {', '.join(sorted(unknown))}")
        entries.append(entry)
    job["inputs"] = entries
    return job


def _patterns(value, where):
    if value is None:
        return None
    patterns = [value] if isinstance(value, str) else value
    if not isinstance(patterns, list) or not all(isinstance(p, str) for p in patterns):
        raise BatchError(f"{where}: pattern must be a glob or a list of globs")
    return patterns


def _matches(relative, patterns):
    name = os.path.basename(relative)
    if not patterns:
        return name.lower().endswith(IMAGE_EXTENSIONS)
    rel = relative.replace(os.sep, "/")
    return any(fnmatch.fnmatch(rel if "/" in p else name, p) for p in patterns)


def _name_key(name):
    # macOS may hand out decomposed (NFD) names for the same files: order must not depend on the host.
    return unicodedata.normalize("NFC", name), name


def _walk(folder, patterns, excluded):
    found = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted((d for d in dirs if not d.startswith(".")
                          and file_identity(os.path.join(root, d)) not in excluded), key=_name_key)
        for name in sorted(files, key=_name_key):
            if name.startswith("."):
                continue  # hidden, and the temporaries of atomic writes
            relative = os.path.relpath(os.path.join(root, name), folder)
            if _matches(relative, patterns):
                found.append((os.path.join(root, name), relative))
    return found


def _depth_for(item_options, name_pattern):
    if item_options["depth"]:
        return item_options["depth"]
    return "half" if name_pattern.lower().endswith(FLOAT_EXTENSIONS) else "16"


def _target(out_dir, relative, name_pattern, depth, where):
    """Where the map of ``relative`` (a path inside an input folder) goes: always inside ``out_dir``."""
    stem = os.path.splitext(os.path.basename(relative))[0]
    ext = ".exr" if depth in ("half", "float") else ".png"
    name = name_pattern.format(stem=stem, name=os.path.basename(relative), ext=ext)
    if os.path.isabs(name) or os.path.splitdrive(name)[0] or ".." in re.split(r"[\\/]", name):
        raise BatchError(f"{where}: the name pattern {name_pattern!r} gives {name!r}, which is not inside the "
                         f"output folder {out_dir}")
    return os.path.join(out_dir, os.path.dirname(relative), name)


def file_identity(path):
    """What makes two paths one file: its device and inode when it exists (through any symbolic link or
    hard link), else its real path (every symbolic link in its folders resolved)."""
    try:
        info = os.stat(path)
    except OSError:
        return ("path", os.path.normcase(os.path.realpath(path)))
    return ("file", info.st_dev, info.st_ino)


def plan(inputs, output, defaults, names=None, patterns=None):
    """Items for ``inputs`` (files, folders, job files), written under ``output`` (a folder, or a
    file when the only input is one image file). ``defaults``: options from the command line.
    ``names``: the output name pattern (default ``DEFAULT_NAME``). Raises ``BatchError``, before
    anything is written, for bad options and for any plan that would write an input (see ``_refusals``)."""
    base = canonical_options(defaults)
    patterns = _patterns(patterns, "--pattern")
    if names is not None:
        checked(options.NAME, names)
    if output is not None:
        checked(options.OUTPUT, output)
    single_file = (
        output is not None and len(inputs) == 1
        and not os.path.isdir(inputs[0]) and not inputs[0].lower().endswith(JOB_EXTENSIONS)
        and not os.path.isdir(output) and not output.endswith(("/", os.sep))
        and bool(os.path.splitext(output)[1])
    )
    if single_file:
        extension = os.path.splitext(output)[1].lower()
        item_options = dict(base)
        item_options["depth"] = base["depth"] or ("half" if extension in FLOAT_EXTENSIONS else "16")
        return _refusals([({"source": inputs[0], "target": output, "options": item_options}, False)])

    # (source, relative path, output folder, options, name pattern, where, found in a folder)
    found = []
    for given in inputs:
        if given.lower().endswith(JOB_EXTENSIONS) and os.path.isfile(given):
            job = read_job_file(given)
            home = os.path.dirname(given)
            job_out = output
            if job_out is None and job.get("output") is not None:
                job_out = os.path.join(home, checked(options.OUTPUT, job["output"], given))
            if job_out is None:
                raise BatchError(f"{given}: no output folder: pass -o or set 'output' in the job file")
            top = {k: job[k] for k in OPTION_KEYS if k in job}
            for k, entry in enumerate(job["inputs"]):
                where = f"{given}: inputs[{k}]"
                local = dict(defaults)
                local.update(top)
                local.update({key: entry[key] for key in OPTION_KEYS if key in entry})
                entry_options = canonical_options(local, where)
                name = checked(options.NAME, entry.get("name", job.get("name", names or DEFAULT_NAME)), where)
                globs = _patterns(entry.get("pattern", job.get("pattern", patterns)), where)
                found += _expand(os.path.join(home, entry["path"]), job_out, entry_options, name, globs, where)
        else:
            if output is None:
                raise BatchError("-o OUT is required unless every input is a job file with 'output'")
            found += _expand(given, output, base, names or DEFAULT_NAME, patterns, given)

    entries = []
    for source, relative, out_dir, item_options, name, where, walked in found:
        item_options = dict(item_options)
        item_options["depth"] = _depth_for(item_options, name)
        entries.append(({"source": source,
                         "target": _target(out_dir, relative, name, item_options["depth"], where),
                         "options": item_options}, walked))
    items = _refusals(entries)
    if not items:
        raise BatchError("no input images found")
    return items


def _expand(given, out_dir, item_options, name, patterns, where):
    if os.path.isdir(given):
        out = file_identity(out_dir)
        excluded = {out} if out != file_identity(given) else set()
        return [(source, relative, out_dir, item_options, name, where, True)
                for source, relative in _walk(given, patterns, excluded)]
    # A missing or unreadable file is an item that fails, not a usage error.
    return [(given, os.path.basename(given), out_dir, item_options, name, where, False)]


def _refusals(entries):
    """The items of ``entries`` (``(item, found in a folder)``) to bake, once nothing the batch writes is
    anything but its own output. Files are compared by identity (``file_identity``), never by spelling.

    * A map found in a folder that the batch itself writes again, and that BumpLab wrote (its metadata holds
      a record), is an earlier result, not an input: it is left out.
    * Any other input that the batch would write is refused (``BatchError``): the item's own output (the
      source named through a symbolic or hard link), or another item's.
    * Two items writing one file, an output whose extension does not fit its depth, a folder where a file
      goes, and an output folder under a file or under a folder that cannot be written are refused too."""
    writers = {file_identity(item["target"]): item for item, _ in entries}
    entries = [(item, walked) for item, walked in entries
               if not (walked and file_identity(item["source"]) in writers and _is_bumplab_map(item["source"]))]
    writers = {}
    for item, _ in entries:
        writers.setdefault(file_identity(item["target"]), []).append(item)
    for item, _ in entries:
        written_by = writers.get(file_identity(item["source"]), [])
        others = [writer for writer in written_by if writer is not item]
        if others:
            raise BatchError(f"{item['source']} is an input, and the map of {others[0]['source']} would overwrite "
                             f"it ({others[0]['target']})")
        if written_by:
            raise BatchError(f"{item['target']}: the output would overwrite its input {item['source']}")
    for first, *more in writers.values():
        if more:
            raise BatchError(f"{first['source']} and {more[0]['source']} would both write {more[0]['target']}")
    folders = {}
    for item, _ in entries:
        _check_target(item)
        folder = os.path.dirname(os.path.abspath(item["target"]))
        if folder not in folders:
            folders[folder] = _unwritable(folder)
        if folders[folder]:
            raise BatchError(f"cannot write {item['target']}: {folders[folder]}")
    return [item for item, _ in entries]


def _is_bumplab_map(path):
    try:
        return isinstance(read_metadata(path).get("inputs"), dict)
    except ImageError:
        return False


def _check_target(item):
    target, depth = item["target"], item["options"]["depth"]
    extension = os.path.splitext(target)[1].lower()
    if depth in ("8", "16") and extension not in INTEGER_EXTENSIONS:
        raise BatchError(f"{target}: {depth}-bit needs a .png or .tif output")
    if depth in ("half", "float") and extension not in FLOAT_EXTENSIONS:
        raise BatchError(f"{target}: {depth} needs an .exr output")
    if os.path.isdir(target):
        raise BatchError(f"{target}: a folder is where the output would go")


def _unwritable(folder):
    """Why no file can be made in ``folder`` (created as needed), or None."""
    existing = folder
    while not os.path.lexists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        return f"{existing} is a file, not a folder"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"{existing} is not writable"
    return None


def parse_slice(text):
    """``"K/N"`` as ``(k, n)``: slice K (1-based) of N. Raises ``BatchError``."""
    match = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", str(text))
    if not match or not 1 <= int(match[1]) <= int(match[2]):
        raise BatchError(f"--slice takes K/N with 1 <= K <= N (K counts from 1), got {text!r}")
    return int(match[1]), int(match[2])


def take_slice(items, k, n):
    """Slice ``k`` of ``n`` (1-based) of a planned batch: every n-th item, from the k-th on.
    ``plan`` orders items by the order of the inputs given and, inside a folder, by relative
    path (names compared in NFC), never by where the storage is mounted; so every machine
    given the same arguments computes the same partition: the n slices are disjoint, their
    union is the batch, and their sizes differ by one at most. Round-robin rather than blocks
    spreads a folder of large maps over all slices."""
    return items[k - 1::n]


# --- one item ------------------------------------------------------------------------------------

def source_digest(path):
    """SHA-256 (hex) of a file's bytes."""
    digest = hashlib.sha256()
    with open_regular_file(path) as f:  # never a FIFO or /dev/zero: either would never end
        try:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
        except OSError as exc:
            raise ImageError(path, f"cannot read ({exc.strerror or exc})") from None
    return digest.hexdigest()


def record(item, digest):
    """What a target records of its inputs; equal records mean the target is up to date."""
    return {"version": FORMAT_VERSION, "source_sha256": digest,
            "options": {key: item["options"][key] for key in OPTION_KEYS}}


def is_up_to_date(item, digest):
    if not os.path.isfile(item["target"]):
        return False
    try:
        return read_metadata(item["target"]).get("inputs") == record(item, digest)
    except ImageError:
        return False


def bake_item(item, force=False):
    """Bake one item (or skip it when up to date); returns a result dict, never raises for a bad input."""
    started = time.perf_counter()
    result = {"source": item["source"], "target": item["target"]}
    try:
        digest = source_digest(item["source"])
        if not force and is_up_to_date(item, digest):
            result["status"] = "skipped"
        else:
            result["size"], result["texel_size"] = _bake(item, digest)
            result["status"] = "baked"
    except (ImageError, NormalMapError) as exc:
        result["status"] = "failed"
        result["reason"] = exc.reason if isinstance(exc, ImageError) else str(exc)
    except Exception as exc:  # an unexpected failure is this item's, not the batch's
        result["status"] = "failed"
        result["reason"] = f"{type(exc).__name__}: {exc}"
    result["seconds"] = round(time.perf_counter() - started, 4)
    return result


def _skipped(item):
    """The "skipped" result when ``item`` is up to date, else None (also when its source cannot be read:
    then baking it reports why)."""
    started = time.perf_counter()
    try:
        if not is_up_to_date(item, source_digest(item["source"])):
            return None
    except ImageError:
        return None
    return {"source": item["source"], "target": item["target"], "status": "skipped",
            "seconds": round(time.perf_counter() - started, 4)}


def _bake(item, digest):
    item_options = item["options"]
    height = read_height(item["source"], channel=item_options["channel"])
    rows, cols = height.shape
    texel = tuple(item_options["texel_size"]) if item_options["texel_size"] else (1.0 / cols, 1.0 / rows)
    convention = item_options["convention"].upper()
    normals = height_to_normal(height, texel_size=texel, scale=item_options["scale"],
                               filter=item_options["filter"], wrap=item_options["wrap"], convention=convention)
    depth = item_options["depth"]
    metadata = {
        "source": os.path.basename(item["source"]),
        "channel": item_options["channel"] or "luminance",
        "filter": item_options["filter"],
        "scale": item_options["scale"],
        "texel_size": list(texel),
        "convention": convention,
        "wrap": item_options["wrap"],
        "encoding": "n*0.5+0.5" if depth in ("8", "16") else "raw",
        "inputs": record(item, digest),
    }
    folder = os.path.dirname(item["target"])
    if folder:
        os.makedirs(folder, exist_ok=True)
    write_normal_map(item["target"], normals, depth=depth, metadata=metadata)
    return [cols, rows], list(texel)


# --- running -------------------------------------------------------------------------------------

def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt()


def run(items, jobs=1, force=False, on_result=None):
    """Bake ``items``; ``on_result(result)`` after each, in completion order. Returns the results
    in item order. First, stale temporaries (``images.remove_stale_temporaries``) go from the
    folders the items write. ``KeyboardInterrupt`` (Ctrl+C, or SIGTERM in the main thread) propagates after
    the workers are stopped and nothing partial remains."""
    on_result = on_result or (lambda result: None)
    # What an earlier run killed without warning (kill -9) left in these folders; a live write is never stale.
    for folder in sorted({os.path.dirname(os.path.abspath(item["target"])) for item in items}):
        remove_stale_temporaries(folder)
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    except ValueError:
        pass  # not the main thread: leave signals alone
    try:
        results = [None] * len(items)
        todo = range(len(items))
        if int(jobs) > 1 and not force:
            # Up-to-date items are found here in a fraction of a pool's start-up: a re-run of an unchanged
            # batch then starts no workers at all.
            todo = []
            for k, item in enumerate(items):
                results[k] = _skipped(item)
                if results[k] is None:
                    todo.append(k)
                else:
                    on_result(results[k])
        jobs = max(1, min(int(jobs), len(todo)))
        if jobs == 1:
            for k in todo:
                try:
                    results[k] = bake_item(items[k], force)
                except BaseException:
                    remove_temporaries(items[k]["target"])  # a second signal may have cut the write's cleanup
                    raise
                on_result(results[k])
            return results
        done = pool.run([items[k] for k in todo], jobs, functools.partial(bake_item, force=force), on_result,
                        lost=_lost, cleanup=_remove_temporaries, name="bumplab-bake-worker")
        for k, result in zip(todo, done):
            results[k] = result
        return results
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _lost(item, exitcode):
    return {"source": item["source"], "target": item["target"], "status": "failed",
            "reason": f"worker process died (exit code {exitcode})"}


def _remove_temporaries(item):
    remove_temporaries(item["target"])
