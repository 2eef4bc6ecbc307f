"""`bumplab compare` under Ctrl+C (issue 11, item 6): it stops, exits 130, leaves a cache whose every entry is
complete, and a re-run renders only what is not cached.

Before: of 26 interrupts, 21 were swallowed inside Cycles' render()/update() (the run went on, exit 0) and 2
ended in a segmentation fault (exit 139). The comparison here is tiny (32x24 px, 1 sample) and interrupted at
random moments, from the arguments being checked until the report is written, a few times in a loop; each run
resumes from the cache the previous ones left.
"""

import os
import random
import re
import signal
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

CLI = "import sys; from bumplab.cli import main; sys.exit(main(sys.argv[1:]))"
ARGS = ["compare", "--samples", "1", "--resolution", "32", "24", "--max-level", "8"]
INTERRUPTS = 8

pytestmark = pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="reads signal masks from /proc")


def _start(out):
    return subprocess.Popen([sys.executable, "-c", CLI, *ARGS, "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _catches_sigterm(pid):
    """Has the process installed a SIGTERM handler, i.e. entered `interrupts.deferred` (Python itself never
    catches SIGTERM)?"""
    try:
        with open(f"/proc/{pid}/status") as status:
            caught = next(line for line in status if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(int(caught.split()[1], 16) & (1 << (signal.SIGTERM - 1)))


def _names(out):
    """The cache's entries (not the hidden temporary of one being written)."""
    cache = out / "cache"
    return sorted(e for e in cache.glob("*.npz") if not e.name.startswith(".")) if cache.is_dir() else []


def _entries(out):
    """The cache's entries, each read completely (a truncated one raises here)."""
    entries = _names(out)
    for entry in entries:
        with np.load(entry) as data:
            assert {name: data[name].shape for name in data.files}, entry
    return entries


def _temporaries(out):
    return [os.path.join(folder, name) for folder, _dirs, names in os.walk(out) for name in names
            if name.startswith(".") or ".tmp" in name]


def _rendered(stdout):
    return int(re.search(r"rendered (\d+) view\(s\)", stdout).group(1))


def _under_way(process):
    """Wait until the process has its handlers in place (or, for a build without them, has had time to start)."""
    started = time.perf_counter()
    while not _catches_sigterm(process.pid) and process.poll() is None and time.perf_counter() - started < 4:
        time.sleep(0.01)
    return time.perf_counter()


def test_ctrl_c_at_random_moments_was_swallowed_by_cycles_or_crashed_and_a_rerun_resumes(tmp_path):
    seed = random.SystemRandom().randrange(1 << 30)
    rng = random.Random(seed)
    out = tmp_path / "compare"
    interrupted, latencies, startup = 0, [], None
    for attempt in range(INTERRUPTS):
        process = _start(out)
        under_way = _under_way(process)
        if startup is None:
            # The first run goes until its first entry is cached, which measures how long starting up takes
            # on this machine now; later runs are interrupted anywhere from the start to a while after that.
            while not _names(out) and process.poll() is None:
                time.sleep(0.01)
            startup = time.perf_counter() - under_way
            time.sleep(rng.uniform(0.0, 1.0))
        else:
            time.sleep(rng.uniform(0.0, startup + 2.0))
        if process.poll() is not None:  # everything left was done before the moment came
            stdout, stderr = process.communicate()
            assert process.returncode == 0, (seed, attempt, stderr)
            break
        os.killpg(process.pid, signal.SIGINT)  # Ctrl+C reaches the whole process group
        sent = time.perf_counter()
        stdout, stderr = process.communicate(timeout=120)
        latencies.append(time.perf_counter() - sent)
        assert process.returncode == 130, (seed, attempt, process.returncode, stderr[-2000:])
        assert "Traceback" not in stderr and "interrupted" in stderr.splitlines()[-1], (seed, attempt, stderr)
        assert _temporaries(out) == [], (seed, attempt)
        _entries(out)  # every entry left behind is complete
        interrupted += 1
    print(f"\nseed {seed}: {interrupted} interrupts (start-up {startup:.2f} s), stopped after "
          f"{max(latencies, default=0):.2f} s at most")
    assert interrupted >= 3, seed

    cached = _entries(out)
    # A corrupt entry (a truncated zip, as a full disk leaves) is a miss, not a BadZipFile on every later run.
    victim = cached[0]
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 2])
    with pytest.raises(zipfile.BadZipFile):
        np.load(victim)
    done = subprocess.run([sys.executable, "-c", CLI, *ARGS, "--out", str(out)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, (seed, done.stderr[-2000:])
    assert (out / "report.md").is_file()
    complete = _entries(out)
    # Two views per entry: only the entries missing after the interrupts, and the truncated one, were rendered.
    assert _rendered(done.stdout) == 2 * (len(complete) - len(cached) + 1), seed
    again = subprocess.run([sys.executable, "-c", CLI, *ARGS, "--out", str(out)], capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0 and _rendered(again.stdout) == 0
