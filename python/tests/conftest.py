import os
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def flapai_bin():
    """The command line, built by `cargo build --release` (FLAPAI_BIN names another)."""
    candidates = [os.environ.get("FLAPAI_BIN")]
    target = os.environ.get("CARGO_TARGET_DIR")
    if target:
        candidates.append(str(Path(target) / "release" / "flapai"))
    candidates += [str(REPO / "target" / "release" / "flapai"), shutil.which("flapai")]
    for c in candidates:
        if c and Path(c).is_file():
            return c
    raise RuntimeError(
        "the flapai binary was not found: run `cargo build --release` at the repository root "
        "or set FLAPAI_BIN"
    )


@pytest.fixture(scope="session")
def pretrained():
    return REPO / "checkpoints" / "pretrained"
