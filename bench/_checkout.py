"""What the ``--against REF`` benches share: another checkout's tree, and a worker process that runs
its code and answers one JSON line per JSON request (so both trees are measured side by side)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tarfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("ardrone_proto", "groundstation", "sim_backend")

# The first lines of every child that runs a checkout's code (``sys.argv[1]``: the checkout). Its
# packages go first on sys.path, and the finders of an editable install are dropped: the venv maps
# the project's packages to another checkout (``pip install -e``), so a module the measured tree
# lacks would otherwise be imported from that one without a word, and the "baseline" would run
# today's code. ``foreign_modules()`` then lists any project module loaded from elsewhere.
PRELUDE = r"""
import sys
sys.path.insert(0, sys.argv[1])
sys.meta_path[:] = [f for f in sys.meta_path if not getattr(f, "__module__", "").startswith("__editable__")]
def foreign_modules():
    import os
    root = os.path.realpath(sys.argv[1]) + os.sep
    return sorted(
        name for name, mod in list(sys.modules.items())
        if name.split(".")[0] in ("ardrone_proto", "groundstation", "sim_backend")
        and getattr(mod, "__file__", None) and not os.path.realpath(mod.__file__).startswith(root)
    )
"""


def export_ref(ref: str, dest: Path) -> Path:
    """The tree of git ``ref`` of this repository, unpacked under ``dest``."""
    archive = dest / "ref.tar"
    with archive.open("wb") as fh:
        subprocess.run(["git", "-C", str(ROOT), "archive", ref], stdout=fh, check=True)
    out = dest / "tree"
    with tarfile.open(archive) as tar:
        tar.extractall(out, filter="data")
    return out


class JsonWorker:
    """``python -c worker checkout *args`` run in ``checkout``: one JSON line in, one JSON line out."""

    def __init__(self, worker: str, checkout: Path, *args: str) -> None:
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
        self.checkout = checkout
        self.proc = subprocess.Popen(
            [sys.executable, "-c", PRELUDE + worker, str(checkout), *args],
            cwd=checkout,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )

    def ask(self, command: dict[str, Any]) -> dict[str, Any]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(command) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the bench worker for {self.checkout} exited")
        result: dict[str, Any] = json.loads(line)
        if result.get("foreign"):
            foreign = result["foreign"]
            raise RuntimeError(f"the worker for {self.checkout} ran modules of another tree: {foreign}")
        return result

    def close(self) -> None:
        try:
            if self.proc.stdin is not None:
                self.proc.stdin.close()
            self.proc.wait(timeout=30)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()


def callgrind_window(
    cmd: list[str], checkout: Path, go: Path, stop: Path, timeout_s: float
) -> tuple[int, str]:
    """Run ``cmd`` (``valgrind --tool=callgrind --instr-atstart=no ... python -c CHILD ...``): the
    child prints ``READY``, waits for the file ``go``, does the measured work, prints one line and
    waits for the file ``stop``. Instrumentation is on from ``go`` to that line only.
    Returns the instructions collected and the child's line."""
    for f in (go, stop):
        f.unlink(missing_ok=True)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=checkout)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline().strip()
        if first != "READY":
            proc.kill()
            _, err = proc.communicate(timeout=60)
            raise RuntimeError(f"the measured child did not start: {first or err.strip()[-2000:]}")
        subprocess.run(["callgrind_control", "-i", "on", str(proc.pid)], check=True, capture_output=True)
        go.touch()
        line = proc.stdout.readline().strip()
        subprocess.run(["callgrind_control", "-i", "off", str(proc.pid)], check=True, capture_output=True)
        stop.touch()
        _, err = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    found = re.search(r"Collected : (\d+)", err)
    if found is None or int(found.group(1)) == 0:
        raise RuntimeError("callgrind collected nothing (instrumentation not switched on?)")
    return int(found.group(1)), line
