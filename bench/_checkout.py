"""What the ``--against REF`` benches share: another checkout's tree, and a worker process that runs
its code and answers one JSON line per JSON request (so both trees are measured side by side)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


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
            [sys.executable, "-c", worker, str(checkout), *args],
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
