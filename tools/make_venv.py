"""Create or reuse one locked test environment for BumpLab.

    python3 tools/make_venv.py --venv .venv --lock locks/blender-4.5.txt [--python python3.11]

A venv is reused when its interpreter runs, its stamp matches the lock file and the
key modules import; otherwise it is deleted and rebuilt. After it:
  VENV/bin/python -c "import bumplab"   imports this repository as the package `bumplab`
  VENV/bin/bumplab                       is the command-line entry point
Failures end with one line saying why (exit 2), the pip log kept beside the venv.
Only the standard library is used: this runs before anything is installed.
"""

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
STAMP = ".bumplab-lock"
PROBE = "import bpy, numpy, OpenImageIO, pytest, bumplab"


def fail(message):
    print(f"make_venv: {message}", file=sys.stderr)
    sys.exit(2)


def lock_digest(lock: Path) -> str:
    return hashlib.sha256(lock.read_bytes()).hexdigest()


def venv_python(venv: Path) -> Path:
    return venv / "bin" / "python"


def is_healthy(venv: Path, lock: Path) -> bool:
    stamp = venv / STAMP
    if not stamp.is_file() or stamp.read_text().strip() != lock_digest(lock):
        return False
    try:
        probe = subprocess.run([str(venv_python(venv)), "-c", PROBE],
                               capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return probe.returncode == 0


def pip_failure_reason(log_text: str) -> str:
    lowered = log_text.lower()
    if any(s in lowered for s in ("network is unreachable", "connectionerror",
                                  "temporary failure in name resolution",
                                  "max retries exceeded", "connection refused")):
        return "the package registry could not be reached"
    for line in reversed(log_text.splitlines()):
        if line.startswith("ERROR:"):
            return line[len("ERROR:"):].strip()
    return "pip failed"


def link_repository(venv: Path) -> None:
    """Make `import bumplab` resolve to this checkout and add the `bumplab` command."""
    purelib = subprocess.run(
        [str(venv_python(venv)), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True).stdout.strip()
    source_root = venv / "bumplab-src"
    source_root.mkdir(exist_ok=True)
    link = source_root / "bumplab"
    if link.is_symlink() or link.exists():
        link.unlink()
    link.symlink_to(REPO, target_is_directory=True)
    Path(purelib, "bumplab-src.pth").write_text(f"{source_root}\n")
    script = venv / "bin" / "bumplab"
    script.write_text(f"#!{venv_python(venv)}\nimport sys\nfrom bumplab.cli import main\nsys.exit(main())\n")
    script.chmod(0o755)


def build(venv: Path, lock: Path, python: str) -> None:
    shutil.rmtree(venv, ignore_errors=True)
    made = subprocess.run([python, "-m", "venv", str(venv)], capture_output=True, text=True)
    if made.returncode != 0:
        fail(f"could not create {venv} with {python}: {made.stderr.strip().splitlines()[-1:]}")
    log_path = venv.with_name(venv.name + "-install.log")
    with open(log_path, "w") as log:
        installed = subprocess.run(
            [str(venv_python(venv)), "-m", "pip", "install", "--disable-pip-version-check",
             "--no-input", "--progress-bar", "off", "-r", str(lock)],
            stdout=log, stderr=subprocess.STDOUT)
    if installed.returncode != 0:
        reason = pip_failure_reason(log_path.read_text(errors="replace"))
        shutil.rmtree(venv, ignore_errors=True)
        fail(f"installing {lock.name} failed: {reason} (full log: {log_path})")
    link_repository(venv)
    (venv / STAMP).write_text(lock_digest(lock) + "\n")
    if not is_healthy(venv, lock):
        fail(f"{venv} was built but `{PROBE}` fails in it (see {log_path})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--venv", required=True, type=Path)
    parser.add_argument("--lock", required=True, type=Path)
    parser.add_argument("--python", default=sys.executable,
                        help="interpreter to build the venv with")
    parser.add_argument("--optional", action="store_true",
                        help="a missing interpreter skips with a message instead of failing")
    args = parser.parse_args()
    venv = args.venv if args.venv.is_absolute() else REPO / args.venv
    lock = args.lock if args.lock.is_absolute() else REPO / args.lock
    if not lock.is_file():
        fail(f"lock file {lock} is missing")
    python = shutil.which(args.python) or (args.python if os.access(args.python, os.X_OK) else None)
    if python is None:
        if args.optional:
            print(f"make_venv: SKIP {venv.name}: interpreter {args.python} not found")
            sys.exit(3)
        fail(f"interpreter {args.python} not found")
    if is_healthy(venv, lock):
        print(f"make_venv: reusing {venv.name} ({lock.name})")
        return
    if venv.exists():
        print(f"make_venv: {venv.name} is missing, stale or broken; rebuilding")
    print(f"make_venv: building {venv.name} from {lock.name} with {python}")
    build(venv, lock, python)
    print(f"make_venv: {venv.name} ready")


if __name__ == "__main__":
    main()
