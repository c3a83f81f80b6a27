"""scripts/mutation_check.py's mutations still name code that exists: a change that moves the code a
mutation edits makes that mutation stale, and the check would no longer prove the tests."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_mutation_still_applies():
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "mutation_check.py"), "--check"],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "stale" not in out.stdout
