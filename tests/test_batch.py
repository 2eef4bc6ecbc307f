"""Batch bakes (`bumplab bake` over folders and job files): planning, skip/force, fault isolation,
parallel = serial byte for byte, interrupt safety. Pure: no bpy."""

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
import unicodedata

import numpy as np
import pytest

from bumplab.bake import batch
from bumplab.bake.images import read_image, read_metadata, write_image
from bumplab.commands import bake

FORMATS = [("png", "8"), ("png", "16"), ("tif", "8"), ("tif", "16"), ("exr", "half"), ("exr", "float")]
CLI = "import sys; from bumplab.cli import main; sys.exit(main())"


def run_bake(*argv):
    parser = argparse.ArgumentParser(prog="bumplab bake")
    bake.add_arguments(parser)
    return bake.run(parser.parse_args([str(a) for a in argv]))


def cli(*argv, timeout=120):
    return subprocess.run([sys.executable, "-c", CLI, "bake", *map(str, argv)],
                          capture_output=True, text=True, timeout=timeout)


def height(path, seed=0, size=64, depth="16", channels=1):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size] / size
    data = 0.5 + 0.25 * np.sin(2 * np.pi * (xx * (1 + seed % 3) + yy * (1 + seed % 2)))
    data = data + 0.05 * rng.random((size, size))
    data = np.repeat(data[:, :, None], channels, axis=2).astype(np.float32)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    write_image(path, data, depth=depth)


def snapshot(folder):
    """{relative path: bytes} of every file under folder."""
    out = {}
    for root, _, files in os.walk(folder):
        for name in files:
            path = os.path.join(root, name)
            with open(path, "rb") as f:
                out[os.path.relpath(path, folder)] = f.read()
    return out


def hidden_or_temporary(folder):
    return [os.path.join(root, name) for root, _, files in os.walk(folder)
            for name in files if name.startswith(".") or ".tmp" in name]


# --- planning ------------------------------------------------------------------------------------

def test_folder_is_searched_recursively_and_mirrored(tmp_path):
    height(str(tmp_path / "in" / "a.png"))
    height(str(tmp_path / "in" / "rock" / "b.exr"), depth="half")
    height(str(tmp_path / "in" / "rock" / "deep" / "c.tif"), depth="8")
    (tmp_path / "in" / "notes.txt").write_text("not an image")
    assert run_bake(tmp_path / "in", "-o", tmp_path / "out") == 0
    assert sorted(snapshot(tmp_path / "out")) == [
        "a_normal.png", os.path.join("rock", "b_normal.png"), os.path.join("rock", "deep", "c_normal.png")]


def test_pattern_filters_and_name_pattern_sets_the_extension(tmp_path):
    height(str(tmp_path / "in" / "a.png"))
    height(str(tmp_path / "in" / "sub" / "b.exr"), depth="float")
    height(str(tmp_path / "in" / "sub" / "c.exr"), depth="float")
    assert run_bake(tmp_path / "in", "-o", tmp_path / "out", "--pattern", "*.exr",
                    "--name", "{stem}_n.exr", "--jobs", "1") == 0
    assert sorted(snapshot(tmp_path / "out")) == [os.path.join("sub", "b_n.exr"), os.path.join("sub", "c_n.exr")]
    assert read_metadata(tmp_path / "out" / "sub" / "b_n.exr")["encoding"] == "raw"  # half from .exr


def test_outputs_inside_the_input_folder_are_not_rebaked_as_inputs(tmp_path):
    height(str(tmp_path / "a.png"))
    height(str(tmp_path / "b.png"), seed=1)
    for _ in range(2):  # outputs beside the inputs: the second run must not bake a_normal_normal.png
        assert run_bake(tmp_path, "-o", tmp_path, "--jobs", "1") == 0
    assert sorted(os.listdir(tmp_path)) == ["a.png", "a_normal.png", "b.png", "b_normal.png"]


def test_two_inputs_with_the_same_output_are_a_usage_error(tmp_path, capsys):
    height(str(tmp_path / "x" / "h.png"))
    height(str(tmp_path / "y" / "h.png"))
    assert run_bake(tmp_path / "x" / "h.png", tmp_path / "y" / "h.png", "-o", tmp_path / "out") == 2
    assert "would both write" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_toml_job_file_overrides_every_option_per_input(tmp_path):
    height(str(tmp_path / "maps" / "a.png"))
    height(str(tmp_path / "maps" / "b.png"), seed=1)
    height(str(tmp_path / "rgb.exr"), depth="float", channels=3)
    (tmp_path / "job.toml").write_text(
        'output = "normals"\nname = "{stem}_nrm{ext}"\nfilter = "central"\nscale = 0.05\n'
        '[[inputs]]\npath = "maps"\npattern = "a*"\n'
        '[[inputs]]\npath = "rgb.exr"\nchannel = "B"\ndepth = "float"\nfilter = "scharr"\nscale = 0.1\n'
        'texel_size = [0.01, 0.02]\nconvention = "directx"\nwrap = false\nname = "{stem}.exr"\n')
    assert run_bake(tmp_path / "job.toml", "--jobs", "1") == 0
    assert sorted(snapshot(tmp_path / "normals")) == ["a_nrm.png", "rgb.exr"]
    a = read_metadata(tmp_path / "normals" / "a_nrm.png")
    assert (a["filter"], a["scale"], a["wrap"], a["encoding"]) == ("central", 0.05, True, "n*0.5+0.5")
    rgb = read_metadata(tmp_path / "normals" / "rgb.exr")
    assert rgb["inputs"]["options"] == {"filter": "scharr", "scale": 0.1, "texel_size": [0.01, 0.02],
                                        "convention": "directx", "wrap": False, "depth": "float",
                                        "channel": "B"}
    assert rgb["convention"] == "DIRECTX" and rgb["channel"] == "B"


def test_json_job_file_with_plain_paths_and_output_from_the_command_line(tmp_path):
    height(str(tmp_path / "a.png"))
    (tmp_path / "job.json").write_text(json.dumps({"depth": "8", "inputs": ["a.png"]}))
    assert run_bake(tmp_path / "job.json", "-o", tmp_path / "out", "--filter", "prewitt") == 0
    meta = read_metadata(tmp_path / "out" / "a_normal.png")
    assert meta["filter"] == "prewitt" and meta["inputs"]["options"]["depth"] == "8"


@pytest.mark.parametrize("text, match", [
    ('inputs = ["a.png"]\nfliter = "sobel"\n', "unknown key"),
    ('inputs = [{path = "a.png", depth = "12"}]\n', "depth must be one of"),
    ('inputs = []\n', "non-empty"),
    ('inputs = ["a.png"\n', "not a valid job file"),
])
def test_bad_job_files_are_usage_errors_naming_the_file(tmp_path, capsys, text, match):
    height(str(tmp_path / "a.png"))
    (tmp_path / "job.toml").write_text(text)
    assert run_bake(tmp_path / "job.toml", "-o", tmp_path / "out") == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "job.toml") in err and match in err


# --- skip and force ------------------------------------------------------------------------------

def test_up_to_date_outputs_are_skipped_until_data_or_an_option_changes(tmp_path, capsys):
    height(str(tmp_path / "in" / "a.png"))
    height(str(tmp_path / "in" / "b.png"), seed=1)
    out = tmp_path / "out"

    def last_line(*extra):
        capsys.readouterr()
        assert run_bake(tmp_path / "in", "-o", out, "--jobs", "1", *extra) == 0
        return capsys.readouterr().out.splitlines()[-1]

    assert last_line() == "2 baked, 0 skipped, 0 failed"
    stamp = os.stat(out / "a_normal.png").st_mtime_ns
    assert last_line() == "0 baked, 2 skipped, 0 failed"
    assert os.stat(out / "a_normal.png").st_mtime_ns == stamp
    height(str(tmp_path / "in" / "a.png"), seed=7)  # new height data, same name
    assert last_line() == "1 baked, 1 skipped, 0 failed"
    assert last_line("--scale", "0.03") == "2 baked, 0 skipped, 0 failed"
    assert last_line("--scale", "0.03") == "0 baked, 2 skipped, 0 failed"
    before = snapshot(out)
    assert last_line("--scale", "0.03", "--force") == "2 baked, 0 skipped, 0 failed"
    assert snapshot(out) == before  # no timestamps: a rebuild is byte-identical


def test_an_output_with_a_foreign_or_broken_file_is_rebuilt(tmp_path, capsys):
    height(str(tmp_path / "a.png"))
    out = tmp_path / "out"
    (out).mkdir()
    (out / "a_normal.png").write_bytes(b"not a png")
    assert run_bake(tmp_path / "a.png", "-o", out) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "1 baked, 0 skipped, 0 failed"
    assert read_image(out / "a_normal.png").shape == (64, 64, 3)


# --- a mixed batch of 53: serial vs parallel, faults, skip, force, --json -----------------------

@pytest.fixture(scope="module")
def mixed_batch(tmp_path_factory):
    """50 good 64² maps in 6 formats across nested folders, a corrupt PNG, a NaN EXR and an RGB
    file asked for a missing channel, in one job file."""
    root = tmp_path_factory.mktemp("mixed")
    for k in range(50):
        ext, depth = FORMATS[k % len(FORMATS)]
        height(str(root / "maps" / f"set{k % 4}" / f"h{k:02d}.{ext}"), seed=k, depth=depth,
               channels=3 if k % 5 == 0 else 1)
    (root / "maps" / "set1" / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 200)
    nan = np.zeros((64, 64, 1), np.float32)
    nan[10, 20] = np.nan
    write_image(str(root / "maps" / "set2" / "nan.exr"), nan, depth="float")
    height(str(root / "rgb.png"), channels=3)
    (root / "job.toml").write_text(
        'scale = 0.03\n[[inputs]]\npath = "maps"\n[[inputs]]\npath = "rgb.png"\nchannel = "Z"\n')
    return root


def test_mixed_batch_parallel_equals_serial_and_faults_are_isolated(mixed_batch):
    job = mixed_batch / "job.toml"
    serial = cli(job, "-o", mixed_batch / "serial", "--jobs", "1")
    parallel = cli(job, "-o", mixed_batch / "parallel", "--jobs", "2", "--json")
    for done in (serial, parallel):
        assert done.returncode == 1, done.stderr
        for bad, reason in (("corrupt.png", "corrupt"), ("nan.exr", "NaN"), ("rgb.png", "'Z'")):
            line = next(line for line in done.stderr.splitlines() if bad in line)
            assert reason in line.lower() or reason in line
    assert serial.stdout.splitlines()[-1] == "50 baked, 0 skipped, 3 failed"
    assert parallel.stderr.splitlines()[-1] == "50 baked, 0 skipped, 3 failed"
    records = [json.loads(line) for line in parallel.stdout.splitlines()]
    assert records[-1] == {"summary": {"baked": 50, "skipped": 0, "failed": 3}}
    statuses = sorted(r["status"] for r in records[:-1])
    assert statuses == ["baked"] * 50 + ["failed"] * 3
    assert all(r["reason"] for r in records[:-1] if r["status"] == "failed")
    assert len(serial.stdout.splitlines()) == 54  # one plain line per item (53), then the summary

    a, b = snapshot(mixed_batch / "serial"), snapshot(mixed_batch / "parallel")
    assert len(a) == 50 and set(a) == set(b)
    assert [name for name in a if a[name] != b[name]] == []
    assert hidden_or_temporary(mixed_batch / "parallel") == []

    rerun = cli(job, "-o", mixed_batch / "parallel", "--jobs", "2")
    assert rerun.returncode == 1
    assert rerun.stdout.splitlines()[-1] == "0 baked, 50 skipped, 3 failed"
    forced = cli(job, "-o", mixed_batch / "parallel", "--jobs", "2", "--force", "--quiet")
    assert forced.stdout.splitlines() == ["50 baked, 0 skipped, 3 failed"]
    assert snapshot(mixed_batch / "parallel") == b


# --- interrupts ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def slow_batch(tmp_path_factory):
    """Maps big enough that a batch is still writing when it is killed."""
    root = tmp_path_factory.mktemp("slow")
    for k in range(16):
        height(str(root / "in" / f"h{k:02d}.png"), seed=k, size=512)
    return root


def _interrupt(root, out, sig, jobs):
    process = subprocess.Popen(
        [sys.executable, "-c", CLI, "bake", str(root / "in"), "-o", str(out), "--jobs", str(jobs),
         "--json", "--depth", "16"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    first = process.stdout.readline()  # one item done: the batch is under way
    assert json.loads(first)["status"] == "baked"
    if sig == signal.SIGINT:
        os.killpg(process.pid, signal.SIGINT)  # Ctrl+C reaches the whole process group
    else:
        process.send_signal(sig)  # SIGTERM reaches the parent only
    stdout, stderr = process.communicate(timeout=60)
    return process.returncode, first + stdout, stderr


@pytest.mark.parametrize("sig, jobs", [(signal.SIGTERM, 2), (signal.SIGINT, 2), (signal.SIGTERM, 1)])
def test_an_interrupted_batch_leaves_nothing_partial_and_a_rerun_completes_it(slow_batch, tmp_path, sig, jobs):
    out = tmp_path / "out"
    code, stdout, stderr = _interrupt(slow_batch, out, sig, jobs)
    assert code == 130, stderr
    assert "interrupted" in stderr
    records = [json.loads(line) for line in stdout.splitlines()]
    finished = {r["target"] for r in records if "status" in r}
    assert 1 <= len(finished) < 16, stderr  # stopped mid-run
    assert hidden_or_temporary(out) == [], stderr
    written = sorted(os.listdir(out))
    for name in written:  # whatever is there is complete
        assert read_image(out / name).shape == (512, 512, 3)
        assert read_metadata(out / name)["inputs"]["options"]["depth"] == "16"
    time.sleep(0.2)
    assert hidden_or_temporary(out) == []  # no worker wrote anything after the parent exited

    rerun = cli(slow_batch / "in", "-o", out, "--jobs", "2", "--depth", "16")
    assert rerun.returncode == 0, rerun.stderr
    baked, skipped = (int(rerun.stdout.splitlines()[-1].split()[k]) for k in (0, 2))
    assert baked + skipped == 16 and skipped == len(written)
    assert len(os.listdir(out)) == 16
    assert hidden_or_temporary(out) == []


def test_workers_do_not_rerun_an_unguarded_main_script(tmp_path):
    # Like the `bin/bumplab` console script: no `if __name__ == "__main__"` guard.
    script = tmp_path / "bumplab_script.py"
    script.write_text(CLI + "\n")
    for k in range(4):
        height(str(tmp_path / "in" / f"h{k}.png"), seed=k)
    done = subprocess.run([sys.executable, str(script), "bake", str(tmp_path / "in"), "-o", str(tmp_path / "out"),
                           "--jobs", "2"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "4 baked, 0 skipped, 0 failed"
    assert done.stderr == ""


def test_bake_item_reports_instead_of_raising(tmp_path):
    item = {"source": str(tmp_path / "missing.png"), "target": str(tmp_path / "n.png"),
            "options": batch.canonical_options({"depth": "8"})}
    result = batch.bake_item(item)
    assert result["status"] == "failed" and result["reason"] == "no such file"
    assert not (tmp_path / "n.png").exists()


# --- slices (a render farm's share of a batch) ---------------------------------------------------

def test_slices_partition_a_plan_alike_wherever_the_storage_is_mounted(tmp_path):
    names = ["b.png", "a.tif", "z/c.exr", "z/a.png", "m/deep/d.png", "m/e.png", "\u00e9t\u00e9.png", "f.png"]
    roots = {"here": tmp_path / "mnt" / "in", "there": tmp_path / "farm" / "storage" / "in"}
    for where, root in roots.items():
        for name in names:
            if where == "there":  # the same files as a macOS share may list them: decomposed (NFD)
                name = unicodedata.normalize("NFD", name)
            path = root / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(b"")  # planning reads no pixels
    plans = {where: batch.plan([str(root)], str(root.parent / "out"), {}) for where, root in roots.items()}

    def relative(items, where):
        return [unicodedata.normalize("NFC", os.path.relpath(item["target"], roots[where].parent / "out"))
                for item in items]

    everything = relative(plans["here"], "here")
    assert len(everything) == len(names)
    for n in range(1, 9):
        slices = {where: [relative(batch.take_slice(plan, k, n), where) for k in range(1, n + 1)]
                  for where, plan in plans.items()}
        assert slices["here"] == slices["there"]
        flat = [target for part in slices["here"] for target in part]
        assert sorted(flat) == sorted(everything)  # disjoint, and together the whole batch
        sizes = [len(part) for part in slices["here"]]
        assert max(sizes) - min(sizes) <= 1


def test_slices_on_the_command_line_bake_the_batch_once(tmp_path, capsys):
    for k in range(5):
        height(str(tmp_path / "in" / f"set{k % 2}" / f"h{k}.png"), seed=k, size=32)
    assert run_bake(tmp_path / "in", "-o", tmp_path / "whole", "--jobs", "1") == 0
    capsys.readouterr()
    summaries = []
    for k in (1, 2):
        assert run_bake(tmp_path / "in", "-o", tmp_path / "sliced", "--jobs", "1", "--slice", f"{k}/2") == 0
        summaries.append(capsys.readouterr().out.splitlines()[-1])
    assert summaries == ["3 baked, 0 skipped, 0 failed", "2 baked, 0 skipped, 0 failed"]
    assert snapshot(tmp_path / "sliced") == snapshot(tmp_path / "whole")
    # More slices than maps: the spare ones have nothing to do, which is not an error.
    assert run_bake(tmp_path / "in", "-o", tmp_path / "sliced", "--slice", "7/7") == 0
    assert capsys.readouterr().out.splitlines()[-1] == "0 baked, 0 skipped, 0 failed"
    assert batch.parse_slice(" 2 / 5 ") == (2, 5)


@pytest.mark.parametrize("text", ["0/3", "4/3", "3", "a/b", "1/0", "-1/2", "1/2/3", "", "1.0/2"])
def test_a_bad_slice_is_a_usage_error(tmp_path, capsys, text):
    height(str(tmp_path / "in" / "h.png"), size=16)
    assert run_bake(tmp_path / "in", "-o", tmp_path / "out", f"--slice={text}") == 2
    assert "--slice takes K/N with 1 <= K <= N" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_bad_slice_exits_2_from_the_command(tmp_path):
    height(str(tmp_path / "in" / "h.png"), size=16)
    done = cli(tmp_path / "in", "-o", tmp_path / "out", "--slice", "2/1")
    assert done.returncode == 2 and "--slice takes K/N" in done.stderr


def test_batch_benchmark_runs_on_a_small_batch(capsys):
    from bumplab.benchmarks import batch as bench

    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    assert bench.run(parser.parse_args(["--maps", "4", "--size", "32", "--repeats", "1"])) == 0
    out = capsys.readouterr().out
    assert "| 1 |" in out and "| 2 |" in out
    assert "outputs byte-identical across job counts: yes" in out


def test_a_worker_that_dies_fails_only_its_item_and_the_batch_goes_on(slow_batch, tmp_path):
    import multiprocessing

    items = batch.plan([str(slow_batch / "in")], str(tmp_path / "out"), {"depth": "16"})
    killed = []

    def kill_the_workers_once(result):
        if not killed:  # as a crash in a decoder would: no cleanup, no result
            for child in multiprocessing.active_children():
                if child.name == "bumplab-bake-worker":
                    os.kill(child.pid, signal.SIGKILL)
                    killed.append(child.pid)

    results = batch.run(items, jobs=2, on_result=kill_the_workers_once)
    assert killed
    failed = [r for r in results if r["status"] == "failed"]
    assert 1 <= len(failed) <= 2 and all("worker process died" in r["reason"] for r in failed)
    assert sum(r["status"] == "baked" for r in results) == 16 - len(failed)
    assert hidden_or_temporary(tmp_path / "out") == []
    # A re-run completes the batch. A killed worker may have finished its write before it could report, so
    # that output is complete and up to date: the re-run bakes at most the failed ones.
    rerun = [r["status"] for r in batch.run(items, jobs=2)]
    assert "failed" not in rerun and rerun.count("baked") <= len(failed)
    assert len(os.listdir(tmp_path / "out")) == 16


# --- files are read only when they are regular files (issue 11) -------------------------------------------

@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_fifo_or_a_device_as_input_fails_at_once_instead_of_hanging(tmp_path, kind):
    # Hashing the source opened it and read: a FIFO waited for a writer forever, /dev/zero never ended.
    source = tmp_path / "h.png"
    if kind == "fifo":
        os.mkfifo(source)
    else:
        source = "/dev/zero"
    height(str(tmp_path / "good.png"))
    try:
        done = cli(source, tmp_path / "good.png", "-o", tmp_path / "out", "--jobs", "1", timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail(f"bumplab bake hung on {source}")
    assert done.returncode == 1, done.stderr
    what = "a FIFO" if kind == "fifo" else "a device or socket"
    assert done.stderr == f"bumplab bake: {source}: not a regular file ({what}); only files are read\n"
    assert done.stdout.splitlines()[-1] == "1 baked, 0 skipped, 1 failed"


def test_a_fifo_named_like_a_job_file_does_not_hang(tmp_path):
    os.mkfifo(tmp_path / "job.toml")
    script = ("import sys\nfrom bumplab.bake import batch\n"
              "try:\n    batch.read_job_file(sys.argv[1])\nexcept batch.BatchError as exc:\n    print(exc)\n")
    try:  # in a process of its own: the open used to block for ever
        done = subprocess.run([sys.executable, "-c", script, str(tmp_path / "job.toml")], capture_output=True,
                              text=True, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail("reading a FIFO as a job file hung")
    assert done.stdout == (f"{tmp_path / 'job.toml'}: cannot read job file (not a regular file (a FIFO); only files "
                           f"are read)\n")


# --- one rule per option in job files too (bake.options) --------------------------------------------------

@pytest.mark.parametrize("text, match", [
    ('scale = true\ninputs = ["a.png"]\n',
     r"inputs\[0\]: scale must be a number from -1e\+06 to 1e\+06 \(metres\), got True"),
    ('scale = "0.02"\ninputs = ["a.png"]\n', r"scale must be a number .*, got '0.02'"),
    ('scale = 1e308\ninputs = ["a.png"]\n', r"scale must be a number .*, got 1e\+308"),
    ('texel_size = 1e-320\ninputs = ["a.png"]\n', r"texel_size must be a positive number from 1e-09 .*, got 1e-320"),
    ('texel_size = [0.01, -0.01]\ninputs = ["a.png"]\n', r"texel_size must be a positive number"),
    ('wrap = 1\ninputs = ["a.png"]\n', r"wrap must be true or false, got 1"),
    ('channel = ""\ninputs = ["a.png"]\n', r"channel must be a non-empty name, got ''"),
    ('output = ""\ninputs = ["a.png"]\n', r"output must be a non-empty path, got ''"),
])
def test_a_job_files_odd_values_are_refused_with_the_valid_range(tmp_path, capsys, text, match):
    # `scale = true` was read as 1.0; 1e308 and 1e-320 baked all-black maps with exit 0; output = "" wrote
    # beside the job file.
    height(str(tmp_path / "a.png"))
    (tmp_path / "job.toml").write_text(text)
    before = snapshot(tmp_path)
    assert run_bake(tmp_path / "job.toml", *([] if "output" in text else ["-o", tmp_path / "out"])) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and str(tmp_path / "job.toml") in err
    assert re.search(match, err), err
    assert snapshot(tmp_path) == before


# --- nothing of the user's is ever overwritten (issue 11) ------------------------------------------

def test_an_output_naming_its_source_through_a_symlinked_folder_is_refused(tmp_path, capsys):
    # `ln -s . same; bumplab bake rock.png -o same/rock.png` replaced rock.png by its normal map (exit 0).
    height(str(tmp_path / "rock.png"))
    before = snapshot(tmp_path)
    os.symlink(".", tmp_path / "same")
    assert run_bake(tmp_path / "rock.png", "-o", tmp_path / "same" / "rock.png") == 2
    assert f"{tmp_path / 'same' / 'rock.png'}: the output would overwrite its input" in capsys.readouterr().err
    os.unlink(tmp_path / "same")
    assert snapshot(tmp_path) == before


def test_an_output_that_is_a_hard_link_to_its_source_is_refused(tmp_path, capsys):
    height(str(tmp_path / "in" / "rock.png"))
    (tmp_path / "out").mkdir()
    os.link(tmp_path / "in" / "rock.png", tmp_path / "out" / "rock_normal.png")
    before = snapshot(tmp_path)
    assert run_bake(tmp_path / "in" / "rock.png", "-o", tmp_path / "out", "--jobs", "1") == 2
    assert "the output would overwrite its input" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


def test_a_source_that_another_item_writes_is_refused_before_anything_is_baked(tmp_path, capsys):
    # `bumplab bake a.tif a.png -o . --name "{stem}{ext}"` reported 1/1 and a.png became a.tif's map.
    height(str(tmp_path / "a.tif"), seed=1)
    height(str(tmp_path / "a.png"), seed=2)
    before = snapshot(tmp_path)
    assert run_bake(tmp_path / "a.tif", tmp_path / "a.png", "-o", tmp_path, "--name", "{stem}{ext}") == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'a.png'} is an input, and the map of {tmp_path / 'a.tif'} would overwrite it" in err
    assert snapshot(tmp_path) == before


def test_a_folder_baked_into_itself_never_overwrites_its_own_files(tmp_path, capsys):
    height(str(tmp_path / "a.tif"), seed=1)
    height(str(tmp_path / "a.png"), seed=2)
    before = snapshot(tmp_path)
    assert run_bake(tmp_path, "-o", tmp_path, "--name", "{stem}{ext}", "--jobs", "1") == 2
    assert "would overwrite" in capsys.readouterr().err
    assert snapshot(tmp_path) == before
    # The artist's own map where the default name would put ours: refused too, not replaced.
    (tmp_path / "a.tif").unlink()
    (tmp_path / "a_normal.png").write_bytes(b"hand-painted")
    before = snapshot(tmp_path)
    assert run_bake(tmp_path, "-o", tmp_path, "--jobs", "1") == 2
    assert f"{tmp_path / 'a_normal.png'} is an input, and the map of {tmp_path / 'a.png'} would overwrite it" \
        in capsys.readouterr().err
    assert snapshot(tmp_path) == before


def test_a_folder_reached_through_a_symlink_is_compared_by_identity(tmp_path, capsys):
    height(str(tmp_path / "maps" / "a.png"))
    (tmp_path / "maps" / "a_normal.png").write_bytes(b"hand-painted")
    os.symlink(tmp_path / "maps", tmp_path / "alias")
    before = snapshot(tmp_path / "maps")
    assert run_bake(tmp_path / "maps", "-o", tmp_path / "alias", "--jobs", "1") == 2
    assert "would overwrite" in capsys.readouterr().err
    assert snapshot(tmp_path / "maps") == before


@pytest.mark.parametrize("name", ["../{stem}{ext}", "sub/../../{stem}{ext}", "/tmp/{stem}{ext}", "{stem}/../../x{ext}"])
def test_a_name_pattern_cannot_write_outside_the_output_folder(tmp_path, capsys, name):
    # A name with ../ or an absolute path replaced an unrelated file outside the output folder.
    height(str(tmp_path / "in" / "rock.png"))
    victim = tmp_path / "rock.png"
    victim.write_bytes(b"unrelated")
    before = snapshot(tmp_path)
    assert run_bake(tmp_path / "in", "-o", tmp_path / "out", "--name", name, "--jobs", "1") == 2
    assert "which is not inside the output folder" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


def test_a_job_files_name_cannot_write_outside_its_output_folder(tmp_path, capsys):
    height(str(tmp_path / "in" / "rock.png"))
    (tmp_path / "job.toml").write_text('output = "out"\n[[inputs]]\npath = "in"\nname = "../../{stem}{ext}"\n')
    assert run_bake(tmp_path / "job.toml") == 2
    assert f"{tmp_path / 'job.toml'}: inputs[0]: the name pattern" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not (tmp_path.parent / "rock.png").exists()


@pytest.mark.parametrize("name", ["{stem.__class__}{ext}", "{stem[0]}{ext}", "{0}{ext}", "{stem!r}{ext}"])
def test_name_pattern_fields_are_only_stem_name_and_ext(tmp_path, capsys, name):
    # `{stem.__class__}` wrote a file named "<class 'str'>.png".
    height(str(tmp_path / "in" / "rock.png"))
    assert run_bake(tmp_path / "in", "-o", tmp_path / "out", "--name", name) == 2
    assert "--name must be a file name pattern using only {stem}, {name}, {ext}" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_an_output_under_a_file_is_refused_in_one_line(tmp_path):
    # It failed every item with "FileExistsError: [Errno 17] File exists" / "NotADirectoryError: ...".
    height(str(tmp_path / "rock.png"))
    for out in (tmp_path / "rock.png" / "n.png", tmp_path / "rock.png" / "sub" / "maps"):
        done = cli(tmp_path / "rock.png", "-o", out)
        assert done.returncode == 2
        assert done.stderr == (f"bumplab bake: cannot write {out if out.suffix else out / 'rock_normal.png'}: "
                               f"{tmp_path / 'rock.png'} is a file, not a folder\n")


@pytest.fixture
def read_only_folder(tmp_path):
    """A folder no file can be made in, even by root (then through the immutable attribute)."""
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o555)
    locked = []
    if os.access(folder, os.W_OK):
        done = subprocess.run(["chattr", "+i", str(folder)], capture_output=True)
        if done.returncode != 0 or os.access(folder, os.W_OK):
            pytest.skip("cannot make a folder read-only here (root without chattr)")
        locked.append(folder)
    yield folder
    for path in locked:
        subprocess.run(["chattr", "-i", str(path)], check=True)
    folder.chmod(0o755)


def test_an_output_in_a_read_only_folder_is_refused_in_one_line(tmp_path, read_only_folder):
    height(str(tmp_path / "rock.png"))
    for out in (read_only_folder / "n.png", read_only_folder / "sub" / "n.png"):
        done = cli(tmp_path / "rock.png", "-o", out)
        assert done.returncode == 2
        assert done.stderr == f"bumplab bake: cannot write {out}: {read_only_folder} is not writable\n"
    assert os.listdir(read_only_folder) == []


# --- what a kill -9 leaves, a later run sweeps ---------------------------------------------------------------

def test_stale_temporaries_left_by_a_kill_9_are_swept_by_a_later_run(tmp_path):
    from bumplab.bake.images import STALE_SECONDS

    height(str(tmp_path / "in" / "big.exr"), size=2048, depth="float")
    out = tmp_path / "out"
    leftovers = []
    for attempt in range(5):  # kill the whole process group while it writes (the write lasts ~0.1 s)
        process = subprocess.Popen([sys.executable, "-c", CLI, "bake", str(tmp_path / "in" / "big.exr"), "-o",
                                    str(out), "--depth", "float", "--force", "--jobs", "1"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        while process.poll() is None and not leftovers:
            leftovers = [name for name in (os.listdir(out) if out.exists() else []) if ".tmp." in name]
        if leftovers:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        leftovers = [name for name in os.listdir(out) if ".tmp." in name]
        if leftovers:
            break
    assert leftovers, "never caught the write in progress"
    # The next run within STALE_SECONDS leaves it: its writer might still be alive (on another machine).
    rerun = cli(tmp_path / "in", "-o", out, "--depth", "float", "--jobs", "1")
    assert rerun.returncode == 0, rerun.stderr
    assert all((out / name).exists() for name in leftovers)
    # Once stale, a run that writes this folder removes it; not a foreign file, not a fresh one of ours, and
    # nothing in a folder it does not write.
    stale = os.path.getmtime(out) - STALE_SECONDS - 1
    for name in leftovers:
        os.utime(out / name, (stale, stale))
    keep = [out / "notes.tmp.png", out / ".big_normal.0123456789ab.tmp.png",
            tmp_path / "in" / ".x.0123456789ab.tmp.png"]
    for path in keep:
        path.write_bytes(b"keep")
    os.utime(keep[2], (stale, stale))
    rerun = cli(tmp_path / "in", "-o", out, "--depth", "float", "--jobs", "1")
    assert rerun.returncode == 0, rerun.stderr
    assert rerun.stdout.splitlines()[-1] == "0 baked, 1 skipped, 0 failed"
    assert not any((out / name).exists() for name in leftovers)
    assert all(path.exists() for path in keep)
